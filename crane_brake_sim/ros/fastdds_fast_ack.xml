<?xml version="1.0" encoding="UTF-8"?>
<!--
  crane_brake_sim: Fast DDS defaults for the lockstep test bench and for controllers beside it.

  A reliable writer learns that a reader has a sample from the reader's acknowledgement, and the
  reader sends it only in answer to a heartbeat. Fast DDS's default heartbeat period is 3 s, so
  `wait_for_all_acked` after a command (a brake release, a speed set-point, an emergency stop)
  took up to 3 s: every acknowledged command of a test cost about that much wall time. With a
  heartbeat every 10 ms (sent only while a writer has unacknowledged samples) and readers that
  answer within 1 ms, an acknowledged command costs a few milliseconds (bench/command_latency.py).

  Only the heartbeat timing is set: reliability, history and durability stay what each
  endpoint's ROS QoS says. Used by the crane_sim fixture and the node it starts (environment
  variable FASTDDS_DEFAULT_PROFILES_FILE); point your own processes at this file the same way.
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <data_writer profile_name="crane_brake_sim_writer" is_default_profile="true">
    <times>
      <heartbeatPeriod>
        <sec>0</sec>
        <nanosec>10000000</nanosec>
      </heartbeatPeriod>
    </times>
  </data_writer>
  <data_reader profile_name="crane_brake_sim_reader" is_default_profile="true">
    <times>
      <heartbeatResponseDelay>
        <sec>0</sec>
        <nanosec>1000000</nanosec>
      </heartbeatResponseDelay>
    </times>
  </data_reader>
</profiles>
