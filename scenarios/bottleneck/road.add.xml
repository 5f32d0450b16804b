<additional>
  <inductionLoop id="detector" lane="downstream_0" pos="100" period="3600" file="detector.xml"/>
</additional>
