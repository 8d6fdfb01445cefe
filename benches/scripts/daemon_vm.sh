#!/usr/bin/env bash
# Measures `absd run` on vcan0. Needs a kernel with vcan: run it inside the VM,
#   tests/vm/run-in-vm --timeout 300 -- benches/scripts/daemon_vm.sh
# or directly on a Linux box with vcan0 up.
#   1. timer mode at 1 kHz with no traffic for $IDLE_S s: CPU use of the
#      process (utime+stime from /proc/PID/stat over wall time) and peak RSS
#      (VmHWM); status frames go out, no commands (no driver demand);
#   2. with a python-can feeder sending DRIVER_BRAKE and VEHICLE_MOTION every
#      10 ms (no wheel speeds: Python in the TCG guest cannot send them at
#      1 kHz, so all wheels are degraded and get the driver's pressure, and
#      the driver/reference timeouts are raised to 100 periods because the
#      guest's Python misses 10 ms): candump of the command id, count and
#      intervals of BRAKE_PRESSURE_CMD;
#   3. SIGTERM: exit status and the final statistics lines.
# Env: ABSD_BIN (default target/release/absd), ABSD_PYTHON (default .venv/bin/python), IDLE_S, FEED_S.
set -euo pipefail
root=$(cd "$(dirname "$0")/../.." && pwd)
bin=${ABSD_BIN:-$root/target/release/absd}
py=${ABSD_PYTHON:-$root/.venv/bin/python}
idle_s=${IDLE_S:-10}
feed_s=${FEED_S:-5}
work=$(mktemp -d)
trap 'kill $(jobs -p) 2>/dev/null || true; rm -rf "$work"' EXIT
ip link show vcan0 >/dev/null 2>&1 || { ip link add dev vcan0 type vcan && ip link set up vcan0; }

sed -e 's|^path = .*|path = "'"$root"'/dbc/abs.dbc"|' -e 's|^trigger = "frame"|trigger = "timer"|' \
    "$root/tests/e2e/absd-test.toml" > "$work/absd.toml"
echo "== absd $($bin --version) on vcan0, timer mode, 1 ms period"

cpu_ticks() { awk '{print $14 + $15}' "/proc/$1/stat"; }
ABSD__SUPERVISOR__DRIVER_TIMEOUT_PERIODS=100 ABSD__SUPERVISOR__REFERENCE_SPEED_TIMEOUT_PERIODS=100 \
    ABSD__TELEMETRY__INTERVAL_S=5 ABSD_LOG=info "$bin" run --config "$work/absd.toml" 2> "$work/absd.log" &
pid=$!
sleep 2
candump -n 30 vcan0,110:7FF > "$work/status.txt" &
t0=$(date +%s.%N); c0=$(cpu_ticks $pid)
sleep "$idle_s"
t1=$(date +%s.%N); c1=$(cpu_ticks $pid)
hz=$(getconf CLK_TCK)
awk -v c0="$c0" -v c1="$c1" -v t0="$t0" -v t1="$t1" -v hz="$hz" \
    'BEGIN { printf "idle: CPU %.2f %% of one core over %.1f s (utime+stime %d ticks at %d Hz)\n", 100*(c1-c0)/hz/(t1-t0), t1-t0, c1-c0, hz }'
grep -E 'VmHWM|VmRSS|VmLck' "/proc/$pid/status" | tr -s ' \t' ' ' | sed 's/^/idle: /'
echo "idle: status frames seen (of 30 awaited): $(wc -l < "$work/status.txt")"

echo "== feeding DRIVER_BRAKE/VEHICLE_MOTION every 10 ms"
cat > "$work/feed.py" <<'PY'
import sys, time, can, cantools
db = cantools.database.load_file(sys.argv[1]); dur = float(sys.argv[2])
bus = can.Bus(interface="socketcan", channel="vcan0")
def crc8(b):
    c = 0xFF
    for x in b:
        c ^= x
        for _ in range(8):
            c = ((c << 1) ^ 0x1D) & 0xFF if c & 0x80 else (c << 1) & 0xFF
    return c ^ 0xFF
def prot(name, vals, did):
    m = db.get_message_by_name(name); d = bytearray(m.encode(vals)); d[-1] = crc8(bytes([did]) + bytes(d[:-1]))
    return can.Message(arbitration_id=m.frame_id, is_extended_id=False, data=d)
open(sys.argv[3], "w").close()  # started: imports take seconds in the TCG guest
t_end = time.monotonic() + dur; k = 0; nxt = time.monotonic()
while time.monotonic() < t_end:
    c = k % 16
    bus.send(prot("VEHICLE_MOTION", {"VEH_SPD_REF": 20, "VEH_ACC_LONG": 0, "VEH_ACC_LAT": 0, "VEH_YAW_RATE": 0, "VEH_MOTION_ALIVE": c, "VEH_MOTION_CRC": 0}, 0xB0))
    bus.send(prot("DRIVER_BRAKE", {"DRV_MC_PRESSURE": 50, "DRV_BRAKE_PEDAL": 1, "DRV_BRAKE_ALIVE": c, "DRV_BRAKE_CRC": 0}, 0xC0))
    k += 1
    nxt += 0.010
    time.sleep(max(0.0, nxt - time.monotonic()))
bus.shutdown()
print(f"feeder: {k} DRIVER_BRAKE + VEHICLE_MOTION pairs in {dur} s")
PY
"$py" "$work/feed.py" "$root/dbc/abs.dbc" "$feed_s" "$work/started" &
feeder=$!
for _ in $(seq 600); do [ -e "$work/started" ] && break; sleep 0.1; done
sleep 0.5
timeout $((feed_s - 2)) candump -t d -n 1000 vcan0,100:7FF > "$work/cmd.txt" || true
wait $feeder
"$py" - "$work/cmd.txt" <<'PY'
import sys, statistics
dts = []
for line in open(sys.argv[1]):
    p = line.split()
    if len(p) > 2 and p[0].startswith("("):
        dts.append(float(p[0].strip("()")) * 1000)
dts = dts[1:]
if dts:
    s = sorted(dts)
    print(f"commands: {len(dts)+1} BRAKE_PRESSURE_CMD frames; interval median {statistics.median(s):.3f} ms, "
          f"p99 {s[int(0.99*(len(s)-1))]:.3f} ms, max {s[-1]:.3f} ms; {len(dts)/ (sum(dts)/1000):.0f} per s")
else:
    print("commands: none seen")
PY
head -3 "$work/cmd.txt" | sed 's/^/candump: /'
kill -TERM $pid
set +e; wait $pid; rc=$?; set -e
echo "SIGTERM: exit status $rc"
grep -E "final|shutdown|ready|error|warn" "$work/absd.log" | sed 's/\x1b\[[0-9;]*m//g' | tail -12
