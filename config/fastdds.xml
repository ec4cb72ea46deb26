<?xml version="1.0" encoding="UTF-8"?>
<!-- Fast DDS profile of the throw_cell nodes (used unless FASTRTPS_DEFAULT_PROFILES_FILE
     is already set). A throw publishes a few hundred samples in milliseconds; a reliable
     writer repairs samples a reader missed only at its next heartbeat, 3 s by default.
     20 ms lets a recorder that stops right after a campaign still have every sample.
     A participant that sends nothing for its lease is dropped by the others: 10 s here,
     announced every second. With 2 s, a machine that stalled every process for 3 s
     (a loaded VM) left a node's action server unseen by the others for 35 s and more,
     in 5 of 40 such freezes (tools/freeze_cell.py): a participant that was dropped but
     did not drop the others in turn is not sent the others' endpoints again
     (asymmetric rediscovery, Fast DDS issues #155 and #457). A killed node stays in the
     graph for the lease; the Monte-Carlo node gives a silent simulator up after
     simulator_timeout anyway. The recorder alone announces 2 s
     (config/fastdds_recorder.xml): a killed recorder's readers hold the simulators'
     keep-all streams until they are dropped.
     A service server takes a request as soon as its reader matches the client's writer,
     but answers only once its response writer has matched the client's reader too
     (rmw_fastrtps waits for that up to the writer's max_blocking_time, 100 ms by
     default, and drops the answer after it). A node that has just started, on a busy
     machine, can take longer than that: its first goal responses were lost, and a
     restarted simulator looked dead. 2 s here.
     User data goes over UDP (the default unicast locator), not shared memory. Fast DDS
     2.14's shared-memory transport checks a port whose listener stopped answering, and a
     send to a killed (or stopped) process's port can block the sending thread for that
     check, 1 s at a time (SharedMemTransport::push_discard, open_port, healthy_check).
     The kill tests' flake that prompted this had another cause (a killed reader's
     backlog, README notes for developers); UDP stays as the transport that a killed
     node cannot stall that way.
     Discovery already avoids shared memory for the same reason. This holds for every
     discovery range: under LOCALHOST rmw_fastrtps adds its own shared-memory transport,
     but no reader listens on it. -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="throw_cell_participant" is_default_profile="true">
    <rtps>
      <defaultUnicastLocatorList>
        <locator><udpv4/></locator>
      </defaultUnicastLocatorList>
      <builtin>
        <discovery_config>
          <leaseDuration><sec>10</sec><nanosec>0</nanosec></leaseDuration>
          <leaseAnnouncement><sec>1</sec><nanosec>0</nanosec></leaseAnnouncement>
        </discovery_config>
      </builtin>
    </rtps>
  </participant>
  <data_writer profile_name="throw_cell_writer" is_default_profile="true">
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
