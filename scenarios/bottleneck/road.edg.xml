<edges>
  <edge id="upstream" from="a" to="b" numLanes="1" speed="30"/>
  <edge id="neck" from="b" to="c" numLanes="1" speed="12"/>
  <edge id="downstream" from="c" to="d" numLanes="1" speed="30"/>
</edges>
