#!/usr/bin/env bash
# cli/tests/browser/measure.sh N SECONDS (release build first): the view's CPU and the page's frame rate with N demo rigs.
set -u
N=$1; S=$2
cd "$(dirname "$0")/../../.."
B=./target/release/flatland
ZP=$((17000 + RANDOM % 1000)); H1=$((18000 + RANDOM % 500)); H2=$((18600 + RANDOM % 500))
$B view --demo --rigs $N --http 127.0.0.1:$H1 --zenoh-port $ZP > target/browser/demo.$N.out 2>target/browser/demo.$N.err &
DEMO=$!
sleep 3
$B view -e tcp/127.0.0.1:$ZP --http 127.0.0.1:$H2 > target/browser/view.$N.out 2>target/browser/view.$N.err &
VIEW=$!
sleep 3
ticks() { awk '{print $14+$15}' /proc/$1/stat; }
HZ=$(getconf CLK_TCK)
v0=$(ticks $VIEW); d0=$(ticks $DEMO); t0=$(date +%s.%N)
PLAYWRIGHT_DIR=target/browser node cli/tests/browser/measure.mjs http://127.0.0.1:$H2/ $S > target/browser/page.$N.json
v1=$(ticks $VIEW); d1=$(ticks $DEMO); t1=$(date +%s.%N)
# Idle: the page closed.
sleep 1; v2=$(ticks $VIEW); t2=$(date +%s.%N); sleep 5; v3=$(ticks $VIEW); t3=$(date +%s.%N)
python3 - "$N" "$HZ" "$v0" "$v1" "$d0" "$d1" "$t0" "$t1" "$v2" "$v3" "$t2" "$t3" <<'PY'
import json,sys
n,hz,v0,v1,d0,d1,t0,t1,v2,v3,t2,t3=sys.argv[1:]
hz=float(hz); w=float(t1)-float(t0); w2=float(t3)-float(t2)
p=json.load(open(f"target/browser/page.{n}.json"))
print(json.dumps({"rigs":int(n),"window_s":round(w,1),"page_fps":round(p["fps"],1),"frames_per_s":round(p["frames_per_s"],1),
 "page_errors":p["errors"],"view_cpu_pct":round(100*(float(v1)-float(v0))/hz/w,1),
 "view_idle_cpu_pct":round(100*(float(v3)-float(v2))/hz/w2,1),
 "demo_cpu_pct":round(100*(float(d1)-float(d0))/hz/w,1)}))
PY
curl -s 127.0.0.1:$H2/stats | python3 -c "import json,sys; s=json.load(sys.stdin); print('frame_bytes', s['frame_bytes'], 'skipped', s['dropped']['frames_skipped'], 'page_fps', s['page_fps'][:3])"
kill -TERM $VIEW $DEMO; wait $VIEW $DEMO 2>/dev/null
