"""Build a one-message tf2_msgs (TFMessage) from the PyPI ROS 2 wheels: no cmake, no colcon.

    python test/ros/build_tf2_msgs.py PREFIX
    PYTHONPATH=PREFIX/python LD_LIBRARY_PATH=PREFIX/lib python -c 'import tf2_msgs.msg'

The wheels carry the rosidl generators and the headers and libraries of geometry_msgs, but no
tf2_msgs; without its type support nothing can receive /tf_static. The message is the official
definition, so its type hash is the official one (RIHS01_e369d0f0...) and DDS matches it with
any ROS 2 Jazzy tf2 publisher. The tests use it to exercise the node's own /tf_static reader;
only test processes started with that environment see it.
"""

from __future__ import annotations

import logging
from pathlib import Path
import shutil
import subprocess
import sys
import sysconfig

DEFINITION = 'geometry_msgs/TransformStamped[] transforms\n'
PKG, NAME, STEM = 'tf2_msgs', 'TFMessage', 'tf_message'
TYPESUPPORTS = ('rosidl_typesupport_c', 'rosidl_typesupport_fastrtps_c',
                'rosidl_typesupport_introspection_c')


def _generate(src: Path, out: Path, share: Path) -> None:
    """The C, Python and type support sources (the rosidl_cli extensions, called directly:
    a venv with both .dist-info and .egg-info lists each entry point twice and rosidl refuses
    to choose)."""
    logging.getLogger('rosidl_cli').setLevel(logging.ERROR)     # the duplicates, again
    from rosidl_generator_c.cli import GenerateC
    from rosidl_generator_py.cli import GeneratePython
    from rosidl_typesupport_c.cli import GenerateCTypesupport
    from rosidl_typesupport_fastrtps_c.cli import GenerateFastRTPSCTypesupport
    from rosidl_typesupport_introspection_c.cli import GenerateIntrospectionCTypesupport

    for name, cls in (('c', GenerateC), ('py', GeneratePython), ('ts_c', GenerateCTypesupport),
                      ('fastrtps_c', GenerateFastRTPSCTypesupport),
                      ('introspection_c', GenerateIntrospectionCTypesupport)):
        cls(name).generate(PKG, [f'{src}:msg/{NAME}.msg'], [str(share)], output_path=out / name)


def build(prefix: str | Path) -> Path:
    """Build into ``prefix`` (lib/ and python/); CalledProcessError or ImportError if it cannot."""
    prefix = Path(prefix)
    venv = Path(sys.prefix)
    work = prefix / 'work'
    shutil.rmtree(prefix, ignore_errors=True)
    (work / 'src' / 'msg').mkdir(parents=True)
    (work / 'src' / 'msg' / f'{NAME}.msg').write_text(DEFINITION)
    gen = work / 'gen'
    _generate(work / 'src', gen, venv / 'share')
    headers = work / 'include' / PKG
    for part in ('c', 'ts_c', 'fastrtps_c', 'introspection_c'):
        shutil.copytree(gen / part / 'msg', headers / 'msg', dirs_exist_ok=True,
                        ignore=shutil.ignore_patterns('*.json', '*.c', '*.cpp'))
    lib, py = prefix / 'lib', prefix / 'python' / PKG
    lib.mkdir()
    (py / 'msg').mkdir(parents=True)
    import numpy

    inc = [f'-I{work / "include"}', f'-I{venv / "include"}', f'-I{numpy.get_include()}',
           f'-I{sysconfig.get_paths()["include"]}']
    inc += [f'-I{d}' for d in sorted((venv / 'include').iterdir()) if d.is_dir()]
    link = [f'-L{venv / "lib"}', f'-L{lib}', f'-Wl,-rpath,{lib}', f'-Wl,-rpath,{venv / "lib"}']

    def cc(sources: list[Path], output: Path, libs: list[str]) -> None:
        compiler = 'g++' if any(s.suffix == '.cpp' for s in sources) else 'gcc'
        subprocess.run([compiler, '-O1', '-fPIC', '-shared', '-w', *inc, *map(str, sources),
                        '-o', str(output), *link, *(f'-l{x}' for x in libs)],
                       check=True, capture_output=True, text=True)

    detail = gen / 'c' / 'msg' / 'detail'
    gc, geo = f'{PKG}__rosidl_generator_c', 'geometry_msgs__rosidl_'
    cc([detail / f'{STEM}__{x}.c' for x in ('functions', 'description', 'type_support')],
       lib / f'lib{gc}.so', [f'{geo}generator_c', 'std_msgs__rosidl_generator_c',
                             'builtin_interfaces__rosidl_generator_c', 'rosidl_runtime_c',
                             'rcutils'])
    cc([gen / 'fastrtps_c' / 'msg' / 'detail' / f'{STEM}__type_support_c.cpp'],
       lib / f'lib{PKG}__rosidl_typesupport_fastrtps_c.so',
       [gc, f'{geo}typesupport_fastrtps_c', f'{geo}generator_c', 'rosidl_typesupport_fastrtps_c',
        'rosidl_runtime_c', 'fastcdr', 'rmw', 'rcutils'])
    cc([gen / 'introspection_c' / 'msg' / 'detail' / f'{STEM}__type_support.c'],
       lib / f'lib{PKG}__rosidl_typesupport_introspection_c.so',
       [gc, f'{geo}typesupport_introspection_c', 'rosidl_typesupport_introspection_c',
        'rosidl_runtime_c'])
    cc([gen / 'ts_c' / 'msg' / f'{STEM}__type_support.cpp'],
       lib / f'lib{PKG}__rosidl_typesupport_c.so',
       [gc, 'rosidl_typesupport_c', 'rosidl_runtime_c', 'rcutils'])
    cc([gen / 'py' / 'msg' / f'_{STEM}_s.c'], lib / f'lib{PKG}__rosidl_generator_py.so',
       [gc, f'{geo}generator_py', f'{geo}generator_c', 'rosidl_runtime_c', 'rcutils'])
    for ts in TYPESUPPORTS:
        cc([gen / 'py' / f'_{PKG}_s.ep.{ts}.c'], py / f'{PKG}_s__{ts}.so',
           [f'{PKG}__rosidl_generator_py', f'{PKG}__{ts}', gc, 'rmw', 'rosidl_runtime_c',
            'rcutils'])
    for f in (gen / 'py' / 'msg').glob('*.py'):
        shutil.copy(f, py / 'msg')
    (py / '__init__.py').write_text('')
    shutil.rmtree(work)
    return prefix


if __name__ == '__main__':
    print(build(sys.argv[1]))
