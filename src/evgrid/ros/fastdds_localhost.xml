<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS profile that keeps every ROS 2 participant of this process on the loopback interface.

  - The only transport is UDPv4 whitelisted to 127.0.0.1 (no builtin transports), so sockets
    listen on 127.0.0.1 only.
  - Discovery goes to the unicast initial peer 127.0.0.1; no multicast locator is configured.

  Use it with ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST and a private ROS_DOMAIN_ID (see
  evgrid.ros.localhost_environment). With LOCALHOST rmw_fastrtps adds its own SHM and UDPv4
  transports; those bind unused output sockets on every interface but send only to the loopback
  initial peers. Measured with strace on a two-process pub/sub: every sendto/sendmsg destination
  was 127.0.0.1 (and with ROS_AUTOMATIC_DISCOVERY_RANGE=SYSTEM_DEFAULT every bind was too).
-->
<dds xmlns="http://www.eprosima.com">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>udp_loopback</transport_id>
        <type>UDPv4</type>
        <interfaceWhiteList>
          <address>127.0.0.1</address>
        </interfaceWhiteList>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="evgrid_localhost" is_default_profile="true">
      <rtps>
        <userTransports>
          <transport_id>udp_loopback</transport_id>
        </userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
        <builtin>
          <metatrafficUnicastLocatorList>
            <locator><udpv4><address>127.0.0.1</address></udpv4></locator>
          </metatrafficUnicastLocatorList>
          <initialPeersList>
            <locator><udpv4><address>127.0.0.1</address></udpv4></locator>
          </initialPeersList>
        </builtin>
        <defaultUnicastLocatorList>
          <locator><udpv4><address>127.0.0.1</address></udpv4></locator>
        </defaultUnicastLocatorList>
      </rtps>
    </participant>
  </profiles>
</dds>
