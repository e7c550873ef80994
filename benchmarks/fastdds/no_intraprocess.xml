<?xml version="1.0" encoding="UTF-8" ?>
<!-- Fast DDS intra-process delivery off (default FULL): for comparison only. -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <library_settings>
    <intraprocess_delivery>OFF</intraprocess_delivery>
  </library_settings>
</profiles>
