<?xml version="1.0" encoding="UTF-8"?>
<!-- The start-up probe announces itself every 100 ms for 4 s after it starts (Fast DDS's
     default: 5 times, then every 3 s). In LOCALHOST discovery a participant that starts
     after those first five and misses the probe with its own announcements waits for
     the probe's next one, up to 3 s later: that wait is Fast DDS's with any node (see
     bench_startup.py), not the start-up of the executable measured. -->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <participant profile_name="startup_probe" is_default_profile="true">
      <rtps>
        <builtin>
          <discovery_config>
            <initialAnnouncements>
              <count>40</count>
              <period><nanosec>100000000</nanosec></period>
            </initialAnnouncements>
          </discovery_config>
        </builtin>
      </rtps>
    </participant>
  </profiles>
</dds>
