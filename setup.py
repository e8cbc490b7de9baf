from glob import glob

from setuptools import find_packages, setup

package_name = 'gpinet_ros'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'test.*', 'benchmarks', 'benchmarks.*', 'studies',
                                    'studies.*']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.yaml') + glob('config/*.xml')),
        ('share/' + package_name + '/launch', glob('launch/*.launch.py')),
        ('share/' + package_name + '/weights', glob('weights/*.pt') + glob('weights/*.md')),
        ('share/' + package_name + '/data', glob('data/*.json') + glob('data/*.md')),
        ('share/' + package_name + '/data/kitti_clip', glob('data/kitti_clip/*.json')
         + glob('data/kitti_clip/LICENSE*')),
        ('share/' + package_name + '/data/kitti_clip/velodyne',
         glob('data/kitti_clip/velodyne/*')),
        ('share/' + package_name + '/data/3dmatch_redkitchen', glob('data/3dmatch_redkitchen/*')),
        ('share/' + package_name + '/data/mulran_kaist03', glob('data/mulran_kaist03/*.txt')),
        ('share/' + package_name + '/data/mulran_kaist03/scans',
         glob('data/mulran_kaist03/scans/*.pcd')),
    ],
    # Loose ranges here; the pins that are tested are in requirements*.txt. rclpy and the
    # message packages come from ROS 2 (package.xml), not from pip.
    install_requires=['setuptools', 'numpy', 'pyyaml', 'torch>=2.1', 'open3d-cpu>=0.18',
                      'small-gicp>=1.0'],
    extras_require={
        'eval': ['kiss-matcher>=1.0', 'tqdm', 'matplotlib'],   # gpinet-eval and its peers
        'train': ['tqdm'],                                      # gpinet-train, gpinet-make-data
        'bag': ['rosbags>=0.10'],                               # gpinet-player on rosbag2 files
        'test': ['pytest', 'flake8', 'psutil', 'kiss-icp>=1.0', 'rosbags>=0.10', 'tqdm',
                 'kiss-matcher>=1.0', 'matplotlib'],
    },
    python_requires='>=3.10',
    zip_safe=True,
    maintainer='gpinet_ros maintainers',
    maintainer_email='maintainers@gpinet-ros.dev',
    description='Learned point-cloud registration (GPI-Net) for ROS 2',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'register_node = gpinet_ros.ros.node:main',
            'gpinet-player = gpinet_ros.ros.player:main',
            'gpinet-demo = gpinet_ros.demo:main',
            'gpinet-register = gpinet_ros.core.cli:main',
            'gpinet-eval = gpinet_ros.evaluation.evaluate:main',
            'gpinet-train = gpinet_ros.learning.train:main',
            'gpinet-make-data = gpinet_ros.learning.data:main',
        ],
    },
)
