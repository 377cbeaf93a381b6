<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS default participant profile for the tdct suite (tdct-bringup sets
  FASTDDS_DEFAULT_PROFILES_FILE to this file unless the environment names one already).

  Why: a participant started after another one learns of it from the other's announcements.
  Fast DDS announces 5 times at 0.1 s when a participant starts, then every 3 s; a node that
  came up more than 0.5 s after another waited up to 3 s to see it (measured here: 0.13 s or
  1.1-2.9 s, about half each), and the suite's start-up is a chain of such waits (simulated
  rig -> drivers -> FBGS -> model). Announcing every 0.2 s for the first 6 s of each
  participant's life makes every such wait <= 0.2 s (8 of 8 tries: 0.13-0.14 s); after that
  the default 3 s period holds.

  listenSocketBufferSize: ten participants starting at once on 2 cores send discovery in
  bursts while their receive threads wait for CPU; at the system's default receive buffer
  (net.core.rmem_default, 208 KiB here: about 100 datagrams) the kernel dropped 329 UDP
  datagrams during one suite start-up (/proc/net/snmp RcvbufErrors), and a reliable
  discovery message that is lost waits for the sender's next heartbeat. 2 MiB: 0-53 drops
  (the kernel caps it at net.core.rmem_max; memory is only used as data queues).

  Only these change; the rmw's other settings (ROS_AUTOMATIC_DISCOVERY_RANGE, transports,
  QoS) stay its own.
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="tdct_startup_discovery" is_default_profile="true">
    <rtps>
      <listenSocketBufferSize>2097152</listenSocketBufferSize>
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
