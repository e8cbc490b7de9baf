<?xml version="1.0" encoding="UTF-8" ?>
<!-- Fast DDS: a 16 MB shared-memory segment, so that whole LiDAR scans (2 MB for 124k points)
     go through shared memory instead of being cut into UDP fragments on the same machine.
     Give it to the driver (publisher) and to register_node alike:
       export FASTRTPS_DEFAULT_PROFILES_FILE=<share>/gpinet_ros/config/fastdds_large_messages.xml
     benchmarks/bench_odometry.py measures the difference with this file (README). -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>shm_large_messages</transport_id>
      <type>SHM</type>
      <segment_size>16777216</segment_size>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="gpinet_large_messages" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>shm_large_messages</transport_id>
      </userTransports>
      <useBuiltinTransports>true</useBuiltinTransports>
    </rtps>
  </participant>
</profiles>
