<?xml version="1.0" encoding="UTF-8" ?>
<!-- Fast DDS transports for camera-sized messages on one host: shared memory with segments large
     enough for a 640x480 depth image, and UDP socket buffers that hold a few frames. Without it,
     best-effort (sensor-data) images over ~200 kB are mostly dropped on loopback. -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>crog_shm</transport_id>
      <type>SHM</type>
      <segment_size>33554432</segment_size>
      <maxMessageSize>8388608</maxMessageSize>
    </transport_descriptor>
    <transport_descriptor>
      <transport_id>crog_udp</transport_id>
      <type>UDPv4</type>
      <sendBufferSize>8388608</sendBufferSize>
      <receiveBufferSize>8388608</receiveBufferSize>
      <!-- loopback only: no DDS traffic leaves this machine -->
      <interfaceWhiteList>
        <address>127.0.0.1</address>
      </interfaceWhiteList>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="crog_participant" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>crog_shm</transport_id>
        <transport_id>crog_udp</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
</profiles>
