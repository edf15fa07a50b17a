<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS profile of the graph in containers (docker/compose.yaml sets
  FASTRTPS_DEFAULT_PROFILES_FILE / FASTDDS_DEFAULT_PROFILES_FILE to it). It is the project's
  profile (ros_ws/src/wpmec_msgs_py/wpmec_msgs_py/fastdds.xml: the participant's lease times,
  kept equal to it by tests/unit/test_docker_files.py) plus what a network between the nodes
  needs:

  * UDPv4 only, no shared-memory transport: containers do not share /dev/shm (the same as
    FASTDDS_BUILTIN_TRANSPORTS=UDPv4, which compose sets as well).
  * heartbeatPeriod 0.1 s for reliable writers (Fast DDS default 3 s): over UDP a sample can be
    lost (a reader starved of CPU overflows its socket buffer), and a reliable reader delivers in
    order, so the samples after a lost one wait for its repair, which the writer sends when a
    heartbeat brings the reader's NACK. Measured with the default (kill -9 of the simulator at
    rate 5): the recorder never got the metrics of the 9 slots before the kill (163-171), held
    behind a lost sample that the killed writer could no longer repair.
-->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>wpmec_udp</transport_id>
        <type>UDPv4</type>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="wpmec_participant_udp" is_default_profile="true">
      <rtps>
        <useBuiltinTransports>false</useBuiltinTransports>
        <userTransports>
          <transport_id>wpmec_udp</transport_id>
        </userTransports>
        <builtin>
          <discovery_config>
            <leaseDuration><sec>5</sec><nanosec>0</nanosec></leaseDuration>
            <leaseAnnouncement><sec>0</sec><nanosec>250000000</nanosec></leaseAnnouncement>
          </discovery_config>
        </builtin>
      </rtps>
    </participant>
    <data_writer profile_name="wpmec_writer_udp" is_default_profile="true">
      <times>
        <heartbeatPeriod><sec>0</sec><nanosec>100000000</nanosec></heartbeatPeriod>
      </times>
    </data_writer>
  </profiles>
</dds>
