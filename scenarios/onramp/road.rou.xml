<?xml version="1.0"?>
<routes>
  <vType id="car" length="5" minGap="2.5" accel="2.6" decel="4.5" emergencyDecel="9" maxSpeed="50" sigma="0" speedFactor="1" carFollowModel="ACC" emissionClass="HBEFA3/PC_G_EU4" />
  <route id="main" edges="main_up merge main_down" />
  <route id="ramp" edges="ramp merge main_down" />
  <flow id="main" type="car" route="main" begin="0" end="600" vehsPerHour="3000" departSpeed="24" departLane="best" departPos="base" />
  <flow id="ramp" type="car" route="ramp" begin="0" end="600" vehsPerHour="600" departSpeed="17.6" departLane="0" departPos="base" />
</routes>
