<routes>
  <vType id="car" length="5" minGap="2.5" accel="2.6" decel="4.5" emergencyDecel="9" maxSpeed="50" sigma="0" speedFactor="1" carFollowModel="ACC"/>
  <route id="r" edges="q0 q1 q2 q3" repeat="100000"/>
  <vehicle id="v00" type="car" route="r" depart="0" departEdge="3" departPos="64" departSpeed="5" insertionChecks="none"/>
  <vehicle id="v01" type="car" route="r" depart="0" departEdge="3" departPos="52.18181818" departSpeed="5" insertionChecks="none"/>
  <vehicle id="v02" type="car" route="r" depart="0" departEdge="3" departPos="40.36363636" departSpeed="5" insertionChecks="none"/>
  <vehicle id="v03" type="car" route="r" depart="0" departEdge="3" departPos="28.54545455" departSpeed="5" insertionChecks="none"/>
  <vehicle id="v04" type="car" route="r" depart="0" departEdge="3" departPos="16.72727273" departSpeed="5" insertionChecks="none"/>
  <vehicle id="v05" type="car" route="r" depart="0" departEdge="3" departPos="4.909090909" departSpeed="5" insertionChecks="none"/>
  <vehicle id="v06" type="car" route="r" depart="0" departEdge="2" departPos="58.09090909" departSpeed="5" insertionChecks="none"/>
  <vehicle id="v07" type="car" route="r" depart="0" departEdge="2" departPos="46.27272727" departSpeed="5" insertionChecks="none"/>
  <vehicle id="v08" type="car" route="r" depart="0" departEdge="2" departPos="34.45454545" departSpeed="5" insertionChecks="none"/>
  <vehicle id="v09" type="car" route="r" depart="0" departEdge="2" departPos="22.63636364" departSpeed="5" insertionChecks="none"/>
  <vehicle id="v10" type="car" route="r" depart="0" departEdge="2" departPos="10.81818182" departSpeed="5" insertionChecks="none"/>
  <vehicle id="v11" type="car" route="r" depart="0" departEdge="1" departPos="64" departSpeed="5" insertionChecks="none"/>
  <vehicle id="v12" type="car" route="r" depart="0" departEdge="1" departPos="52.18181818" departSpeed="5" insertionChecks="none"/>
  <vehicle id="v13" type="car" route="r" depart="0" departEdge="1" departPos="40.36363636" departSpeed="5" insertionChecks="none"/>
  <vehicle id="v14" type="car" route="r" depart="0" departEdge="1" departPos="28.54545455" departSpeed="5" insertionChecks="none"/>
  <vehicle id="v15" type="car" route="r" depart="0" departEdge="1" departPos="16.72727273" departSpeed="5" insertionChecks="none"/>
  <vehicle id="v16" type="car" route="r" depart="0" departEdge="1" departPos="4.909090909" departSpeed="5" insertionChecks="none"/>
  <vehicle id="v17" type="car" route="r" depart="0" departEdge="0" departPos="58.09090909" departSpeed="5" insertionChecks="none"/>
  <vehicle id="v18" type="car" route="r" depart="0" departEdge="0" departPos="46.27272727" departSpeed="5" insertionChecks="none"/>
  <vehicle id="v19" type="car" route="r" depart="0" departEdge="0" departPos="34.45454545" departSpeed="5" insertionChecks="none"/>
  <vehicle id="v20" type="car" route="r" depart="0" departEdge="0" departPos="22.63636364" departSpeed="5" insertionChecks="none"/>
  <vehicle id="v21" type="car" route="r" depart="0" departEdge="0" departPos="10.81818182" departSpeed="5" insertionChecks="none"/>
</routes>
