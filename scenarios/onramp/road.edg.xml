<?xml version="1.0"?>
<edges>
  <edge id="main_up" from="a" to="b" numLanes="2" speed="30" />
  <edge id="ramp" from="r" to="b" numLanes="1" speed="22" />
  <edge id="merge" from="b" to="c" numLanes="3" speed="30" />
  <edge id="main_down" from="c" to="d" numLanes="2" speed="30" />
</edges>
