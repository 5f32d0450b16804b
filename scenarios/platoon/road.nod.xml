<nodes>
  <node id="start" x="0" y="0"/>
  <node id="end" x="2954.537304" y="0"/>
</nodes>
