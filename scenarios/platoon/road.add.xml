<additional>
  <inductionLoop id="detector" lane="road_0" pos="1567.268652" period="3600" file="detector.xml"/>
</additional>
