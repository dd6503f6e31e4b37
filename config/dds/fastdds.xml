<?xml version="1.0" encoding="UTF-8"?>
<!--
  Fast DDS defaults of every process of the stack, loaded through FASTRTPS_DEFAULT_PROFILES_FILE
  (scripts/env.sh sets it to this file unless it is already set; see docs/design.md, "DDS").

  heartbeatPeriod: how often a reliable writer with unacknowledged samples asks its readers for
  acknowledgements [s + ns]. Fast DDS's default is 3 s, so that a reader that lost a sample (a
  full shared-memory queue, a busy host) waited up to 3 s for its repair, and a finished process
  waited up to 3 s for the acknowledgements of its last samples (formation_ctrl.ros.runner
  waits for them before its publishers go away). 100 ms: a repair within about two steps of a
  20 Hz loop, acknowledgements within ~0.1 s, and heartbeats only while samples are
  unacknowledged.
-->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <data_writer profile_name="formation_ctrl writers" is_default_profile="true">
      <times>
        <heartbeatPeriod>
          <sec>0</sec>
          <nanosec>100000000</nanosec>
        </heartbeatPeriod>
      </times>
    </data_writer>
  </profiles>
</dds>
