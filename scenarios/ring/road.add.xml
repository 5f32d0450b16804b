<additional>
  <inductionLoop id="detector" lane="q0_0" pos="1" period="3600" file="detector.xml"/>
</additional>
