<?xml version="1.0"?>
<nodes>
  <node id="a" x="0" y="0" />
  <node id="b" x="1500" y="0" />
  <node id="c" x="1750" y="0" />
  <node id="d" x="3250" y="0" />
  <node id="r" x="1104.491569" y="-59.77525299" />
</nodes>
