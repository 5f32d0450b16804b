<routes>
  <vType id="car" length="5" minGap="2.5" accel="2.6" decel="4.5" emergencyDecel="9" maxSpeed="50" sigma="0" speedFactor="1" carFollowModel="ACC"/>
  <route id="r" edges="upstream neck downstream"/>
  <flow id="flow" type="car" route="r" begin="0" end="600" vehsPerHour="1800" departSpeed="20" departPos="base"/>
</routes>
