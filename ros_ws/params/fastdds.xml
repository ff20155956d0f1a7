<?xml version="1.0" encoding="UTF-8" ?>
<!-- Fast DDS defaults of every imftc process (scripts/env.sh: FASTRTPS_DEFAULT_PROFILES_FILE).
     Participant lease 3 s (Fast DDS default: 20 s), announced every 0.5 s: a SIGKILLed process
     leaves DDS discovery within 3 s. Until then the reliable keep-all writers keep the samples
     its readers never acknowledge; with the default lease they filled up after a fail-over and
     a write failed ('cannot publish data', measured in the chaos test). -->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <participant profile_name="imftc_participant" is_default_profile="true">
      <rtps>
        <builtin>
          <discovery_config>
            <leaseDuration><sec>3</sec></leaseDuration>
            <leaseAnnouncement><sec>0</sec><nanosec>500000000</nanosec></leaseAnnouncement>
          </discovery_config>
        </builtin>
      </rtps>
    </participant>
  </profiles>
</dds>
