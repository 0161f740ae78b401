<?xml version="1.0" encoding="UTF-8"?>
<!-- piezo_recorder's participant, announced every 0.1 s as every node's (fastdds_nodes.xml),
     and its readers: at most 1000 messages wait in DDS per topic (Fast DDS's default is
     5000), so what a kill can lose beyond the flush interval stays small. A reliable reader
     that is full holds its publishers back; nothing is dropped. -->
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
    <data_reader profile_name="piezo_recorder_readers" is_default_profile="true">
      <topic>
        <resourceLimitsQos>
          <max_samples>1000</max_samples>
          <max_samples_per_instance>1000</max_samples_per_instance>
        </resourceLimitsQos>
      </topic>
    </data_reader>
  </profiles>
</dds>
