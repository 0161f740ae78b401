<?xml version="1.0" encoding="UTF-8"?>
<!-- The node executables' participant: announced every 0.1 s, so that a participant that
     joins later is discovered within that even where its own first announcements were
     missed (Fast DDS's default period is 3 s). See fastdds.py. -->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <participant profile_name="piezo_ros_participant" is_default_profile="true">
      <rtps>
        <builtin>
          <discovery_config>
            <leaseAnnouncement>
              <sec>0</sec>
              <nanosec>100000000</nanosec>
            </leaseAnnouncement>
          </discovery_config>
        </builtin>
      </rtps>
    </participant>
  </profiles>
</dds>
