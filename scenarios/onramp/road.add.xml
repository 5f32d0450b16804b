<?xml version="1.0"?>
<additional>
  <inductionLoop id="detector_main_down_0" lane="main_down_0" pos="300" period="3600" file="detector.xml" />
  <inductionLoop id="detector_main_down_1" lane="main_down_1" pos="300" period="3600" file="detector.xml" />
</additional>
