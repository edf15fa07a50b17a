<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS profile of the wpmec graph (FASTRTPS_DEFAULT_PROFILES_FILE; `wpmec run` and the tests
  set it, see wpmec_msgs_py.middleware). Why: a node that is killed and restarted must rejoin
  within a slot or two.

  * leaseAnnouncement 0.25 s (Fast DDS default 3 s): the running participants announce
    themselves this often, so a restarted one learns of them, and matches its endpoints, within
    a quarter second. Measured (kill -9 + restart of the device scheduler, 100 ms slots):
    default 15-22 slots missed after the node was constructed, with this profile 0-14
    (its first decided slot 0.3-1.4 s after it was constructed; it varies from run to run).
  * leaseDuration 5 s (default 20 s): a killed participant leaves the graph (ros2 node list,
    publisher counts) 5 s after its last announcement instead of 20 s.

  ROS QoS (reliability, history, durability, lifespan) is set per topic by the nodes
  (wpmec_msgs_py.topics); this file only holds what ROS QoS cannot express.
-->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <participant profile_name="wpmec_participant" is_default_profile="true">
      <rtps>
        <builtin>
          <discovery_config>
            <leaseDuration><sec>5</sec><nanosec>0</nanosec></leaseDuration>
            <leaseAnnouncement><sec>0</sec><nanosec>250000000</nanosec></leaseAnnouncement>
          </discovery_config>
        </builtin>
      </rtps>
    </participant>
  </profiles>
</dds>
