<routes>
  <vType id="car" length="5" minGap="2.5" accel="2.6" decel="4.5" emergencyDecel="9" maxSpeed="50" sigma="0" speedFactor="1" carFollowModel="ACC"/>
  <route id="r" edges="road"/>
  <vehicle id="leader" type="car" route="r" depart="0" departEdge="0" departPos="380" departSpeed="20" insertionChecks="none"/>
  <vehicle id="f01" type="car" route="r" depart="0" departEdge="0" departPos="343" departSpeed="20" insertionChecks="none"/>
  <vehicle id="f02" type="car" route="r" depart="0" departEdge="0" departPos="306" departSpeed="20" insertionChecks="none"/>
  <vehicle id="f03" type="car" route="r" depart="0" departEdge="0" departPos="269" departSpeed="20" insertionChecks="none"/>
  <vehicle id="f04" type="car" route="r" depart="0" departEdge="0" departPos="232" departSpeed="20" insertionChecks="none"/>
  <vehicle id="f05" type="car" route="r" depart="0" departEdge="0" departPos="195" departSpeed="20" insertionChecks="none"/>
  <vehicle id="f06" type="car" route="r" depart="0" departEdge="0" departPos="158" departSpeed="20" insertionChecks="none"/>
  <vehicle id="f07" type="car" route="r" depart="0" departEdge="0" departPos="121" departSpeed="20" insertionChecks="none"/>
  <vehicle id="f08" type="car" route="r" depart="0" departEdge="0" departPos="84" departSpeed="20" insertionChecks="none"/>
  <vehicle id="f09" type="car" route="r" depart="0" departEdge="0" departPos="47" departSpeed="20" insertionChecks="none"/>
  <vehicle id="f10" type="car" route="r" depart="0" departEdge="0" departPos="10" departSpeed="20" insertionChecks="none"/>
</routes>
