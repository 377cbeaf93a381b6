<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS default participant profile for the tdct suite (tdct-bringup names this file in
  FASTRTPS_DEFAULT_PROFILES_FILE, the variable Jazzy's Fast DDS 2.14 reads, and in
  FASTDDS_DEFAULT_PROFILES_FILE, Fast DDS 3's, unless the environment names a file already).

  Why: a participant started after another one learns of it from the other's announcements.
  Fast DDS announces 5 times at 0.1 s when a participant starts, then every 3 s. The running
  one answers a new one at once, but (captured on loopback) that answer can come before the
  new one listens; the new one then waits for the running one's next announcement. Measured
  here, a fresh node subscribing to a publisher started 1 s before it: matched after 0.07 s,
  or after ~2.4 s in 4 of 10 tries, and the suite's start-up is a chain of such waits
  (simulated rig -> drivers -> FBGS -> model). Announcing every 0.2 s for the first 6 s of
  each participant's life: 0.07 s, or 0.33 s in 3 of 12 tries. After that the default 3 s
  period holds (an idle suite announces no more often than Fast DDS's default).

  Only this changes; the rmw's other settings (ROS_AUTOMATIC_DISCOVERY_RANGE, transports,
  QoS) stay its own.
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="tdct_startup_discovery" is_default_profile="true">
    <rtps>
      <builtin>
        <discovery_config>
          <initialAnnouncements>
            <count>30</count>
            <period><sec>0</sec><nanosec>200000000</nanosec></period>
          </initialAnnouncements>
        </discovery_config>
      </builtin>
    </rtps>
  </participant>
</profiles>
