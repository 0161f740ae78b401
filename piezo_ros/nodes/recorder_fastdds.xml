<?xml version="1.0" encoding="UTF-8"?>
<!-- piezo_recorder's readers: at most 1000 messages wait in DDS per topic (Fast DDS's
     default is 5000), so what a kill can lose beyond the flush interval stays small.
     A reliable reader that is full holds its publishers back; nothing is dropped. -->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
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
