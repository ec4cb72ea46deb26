<?xml version="1.0" encoding="UTF-8"?>
<!-- Fast DDS profile of the throw_cell nodes (used unless FASTRTPS_DEFAULT_PROFILES_FILE
     is already set). A throw publishes a few hundred samples in milliseconds; a reliable
     writer repairs samples a reader missed only at its next heartbeat, 3 s by default.
     20 ms lets a recorder that stops right after a campaign still have every sample. -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <data_writer profile_name="throw_cell_writer" is_default_profile="true">
    <times>
      <heartbeatPeriod><sec>0</sec><nanosec>20000000</nanosec></heartbeatPeriod>
    </times>
  </data_writer>
</profiles>
