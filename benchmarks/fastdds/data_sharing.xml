<?xml version="1.0" encoding="UTF-8" ?>
<!-- Data sharing forced ON for every writer and reader (default is AUTOMATIC,
     which Fast DDS only uses for bounded, plain types). -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <data_writer profile_name="ds_writer" is_default_profile="true">
    <qos>
      <data_sharing>
        <kind>ON</kind>
      </data_sharing>
    </qos>
  </data_writer>
  <data_reader profile_name="ds_reader" is_default_profile="true">
    <qos>
      <data_sharing>
        <kind>ON</kind>
      </data_sharing>
    </qos>
  </data_reader>
</profiles>
