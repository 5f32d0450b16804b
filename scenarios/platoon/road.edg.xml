<edges>
  <edge id="road" from="start" to="end" numLanes="1" speed="50" spreadType="center"/>
</edges>
