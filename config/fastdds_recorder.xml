<?xml version="1.0" encoding="UTF-8"?>
<!-- Fast DDS profile of the recorder node: config/fastdds.xml but for the lease (the test
     test_the_recorder_profile_differs_from_the_cell_profile_only_in_its_lease checks it).
     A killed recorder's readers never acknowledge again, and the simulators' keep-all
     streams wait for them (max_blocking_time) until the recorder's participant is
     dropped: 2 s here, announced every 0.5 s, so that a killed recorder holds them up
     for at most that; 10 s would make the Monte-Carlo node give the simulators up for
     silence (simulator_timeout, 3 s). -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="throw_cell_recorder_participant" is_default_profile="true">
    <rtps>
      <defaultUnicastLocatorList>
        <locator><udpv4/></locator>
      </defaultUnicastLocatorList>
      <builtin>
        <discovery_config>
          <leaseDuration><sec>2</sec><nanosec>0</nanosec></leaseDuration>
          <leaseAnnouncement><sec>0</sec><nanosec>500000000</nanosec></leaseAnnouncement>
        </discovery_config>
      </builtin>
    </rtps>
  </participant>
  <data_writer profile_name="throw_cell_recorder_writer" is_default_profile="true">
    <qos>
      <reliability>
        <max_blocking_time><sec>2</sec><nanosec>0</nanosec></max_blocking_time>
      </reliability>
    </qos>
    <times>
      <heartbeatPeriod><sec>0</sec><nanosec>20000000</nanosec></heartbeatPeriod>
    </times>
  </data_writer>
</profiles>
