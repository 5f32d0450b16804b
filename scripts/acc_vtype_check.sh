#!/usr/bin/env bash
# Does an exported ACC vType (racer-train calibrate --model acc --sumo-vtypes F) hold, in SUMO's own
# carFollowModel="ACC", the equilibrium gap of the law it was fitted as, s0 + T v? (issue 23,
# docs/results.md "The ACC law per car".)
#
# A straight 8 km single-lane road (lane limit 40 m/s), SUMO alone (no racer, no TraCI): a leader
# (Krauss, sigma 0, maxSpeed 20 m/s) drives 20 m/s, brakes to 10 m/s through a waypoint (a <stop>
# with speed 10 from 4000 m to 5500 m of the road), then returns to 20; one follower of the exported
# vType departs 45 m behind at 20 m/s. Step 0.1 s. The follower's bumper-to-bumper gap comes from
# the FCD output; its steady values at 20 and at DIP m/s are compared with the law's s0 + T v, with
# s0 + minGap + T v (minGap counted twice), and reported as an offset from minGap + T v.
# DIP=12.5 (env) brakes to another speed than 10 m/s; LEN=L gives the follower a vType length (m).
#
# Usage: scripts/acc_vtype_check.sh VTYPES.add.xml [VTYPE_ID] [MODEL.json] [OUT_DIR]
#   VTYPE_ID defaults to acc_trajectory; MODEL.json (the racer model file of the same fit) gives T
#   and s0 (else the vType's tau and minGap are taken for them). OUT_DIR defaults to a temp dir.
set -euo pipefail
[ $# -ge 1 ] || { sed -n '2,16p' "$0"; exit 2; }
VT=$(readlink -f "$1"); ID=${2:-acc_trajectory}; MODEL=${3:-}; W=${4:-$(mktemp -d)}; DIP=${DIP:-10}
[ -z "$MODEL" ] || MODEL=$(readlink -f "$MODEL")
export SUMO_HOME=${SUMO_HOME:-/usr/share/sumo}
mkdir -p "$W"
cd "$W"
cat >nodes.nod.xml <<'EOF'
<nodes>
  <node id="a" x="0" y="0"/>
  <node id="b" x="8000" y="0"/>
</nodes>
EOF
cat >edges.edg.xml <<'EOF'
<edges>
  <edge id="e" from="a" to="b" numLanes="1" speed="40"/>
</edges>
EOF
netconvert --node-files nodes.nod.xml --edge-files edges.edg.xml -o net.net.xml --no-turnarounds >netconvert.log 2>&1
cat >routes.rou.xml <<EOF
<routes>
  <vType id="lead" carFollowModel="Krauss" sigma="0" maxSpeed="20" accel="2.6" decel="4.5" length="5" minGap="2.5" speedFactor="1"/>
  <route id="r" edges="e"/>
  <vehicle id="leader" type="lead" route="r" depart="0" departPos="200" departSpeed="20">
    <stop lane="e_0" startPos="4000" endPos="5500" speed="$DIP"/>
  </vehicle>
  <vehicle id="follower" type="$ID" route="r" depart="0" departPos="150" departSpeed="20"/>
</routes>
EOF
if [ -n "${LEN:-}" ]; then  # a copy of the vType file with the follower's length set
  sed "s/\(<vType id=\"$ID\"\)/\1 length=\"$LEN\"/" "$VT" >vtype.add.xml
else
  cp "$VT" vtype.add.xml
fi
sumo -n net.net.xml -r routes.rou.xml -a vtype.add.xml --step-length 0.1 --end 420 --fcd-output fcd.xml \
  --collision.action warn --no-step-log >sumo.log 2>&1 || { cat sumo.log; exit 1; }
/usr/bin/python3 - vtype.add.xml "$ID" "$MODEL" "$DIP" <<'PY'
import json, sys, xml.etree.ElementTree as ET
vt_file, vid, model, dip = sys.argv[1:5]
vt = next(v for v in ET.parse(vt_file).getroot().iter("vType") if v.get("id") == vid)
min_gap, tau = float(vt.get("minGap")), float(vt.get("tau"))
length = float(vt.get("length", "5"))  # SUMO's passenger default
if model:
    p = json.load(open(model))["params"]
    T, s0 = p["T"], p["s0"]
else:
    T, s0 = tau, min_gap
lead_len = 5.0
rows = []
for ts in ET.parse("fcd.xml").getroot().iter("timestep"):
    veh = {v.get("id"): v for v in ts.iter("vehicle")}
    if "leader" in veh and "follower" in veh:
        L, F = veh["leader"], veh["follower"]
        rows.append((float(ts.get("time")), float(L.get("pos")) - lead_len - float(F.get("pos")),
                     float(L.get("speed")), float(F.get("speed"))))
print(f"vType {vid}: tau={tau} minGap={min_gap} length={length}; law T={T:.4f} s0={s0:.4f}")
print(f"min gap over the run {min(r[1] for r in rows):.2f} m; follower top speed {max(r[3] for r in rows):.2f} m/s")
for v_target, t_lo, t_hi in ((20.0, 0, 200), (float(dip), 200, 360), (20.0, 360, 1e9)):
    steady = [r for r in rows if t_lo <= r[0] < t_hi and abs(r[2] - v_target) < 1e-3 and abs(r[3] - v_target) < 0.01]
    if not steady:
        print(f"v={v_target}: no steady state (leader and follower within 0.01 m/s) found")
        continue
    tail = steady[-50:]  # the last 5 s of the steady stretch
    gap = sum(r[1] for r in tail) / len(tail)
    print(f"v={v_target:g} m/s: steady gap {gap:.3f} m (t {tail[0][0]:.1f}-{tail[-1][0]:.1f} s, {len(steady)} steady steps); "
          f"law s0+T v = {s0 + T * v_target:.3f}; s0+minGap+T v = {s0 + min_gap + T * v_target:.3f}; "
          f"measured - (minGap + T v) = {gap - min_gap - T * v_target:.3f} m")
PY
echo "acc_vtype_check.sh: files in $W"
