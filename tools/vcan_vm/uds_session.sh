#!/bin/sh
# The README's UDS session on vcan0 in the QEMU guest, beside a running stop:
#   abs-bench vcan vm --timeout 1800 -- sh tools/vcan_vm/uds_session.sh
# A lockstep run of paper-fig5 on a road of mu_peak 0.1 with a 20 ms drop of WheelSpeed at
# 1 s (its DTCs), read with `abs-bench uds` (udsoncan) and with can-utils' isotpsend and
# isotprecv through the kernel's ISO-TP. Each Python command takes tens of seconds to start
# in the TCG guest, so the C tools do the last reads, while the stop still runs.
cd "$(dirname "$0")/../.." || exit 1
export PATH="$PWD/.venv/bin:$PATH"
tmp=$(mktemp -d)
sed -e 's/^end_time = "5 s"/end_time = "60 s"/' -e 's/^mu_peak = 0.8 /mu_peak = 0.1 /' scenarios/paper-fig5.toml > "$tmp/fig5-long.toml"
modprobe can-isotp 2>/dev/null; grep -q '^can_isotp ' /proc/modules && echo "# kernel ISO-TP: can_isotp loaded"
abs-bench run --scenario "$tmp/fig5-long.toml" --interface socketcan --channel vcan0 --mode lockstep --cmd-timeout 60 \
    --fault drop@1s+20ms --out "$tmp/run" > "$tmp/run.txt" 2>&1 &
RUN=$!
uds() {
  echo "\$ abs-bench uds --interface socketcan --channel vcan0 $*"
  abs-bench uds --interface socketcan --channel vcan0 "$@"
}
isotp() {  # one request with isotpsend, its response with isotprecv (one PDU, then it exits)
  timeout 10 isotprecv -s 7E0 -d 7E8 vcan0 > "$tmp/isotprecv.txt" &
  recv=$!
  sleep 0.5
  echo "\$ isotprecv -s 7E0 -d 7E8 vcan0 &"
  echo "\$ echo \"$1\" | isotpsend -s 7E0 -d 7E8 vcan0"
  echo "$1" | isotpsend -s 7E0 -d 7E8 vcan0
  wait $recv
  cat "$tmp/isotprecv.txt"
}
i=0  # until the drop's DTCs are there
while [ $i -lt 60 ]; do
  n=$(abs-bench uds --interface socketcan --channel vcan0 read-dtc 2>/dev/null | head -1 | cut -d' ' -f1)
  [ -n "$n" ] && [ "$n" -ge 2 ] 2>/dev/null && break
  i=$((i + 1)); sleep 2
done
uds read-dtc
uds read 0x0101 0x0110
candump -L vcan0,7E0:7F0 > "$tmp/isotp.log" &
DUMP=$!
for req in "22 01 01" "22 01 10" "19 01 FF" "19 02 FF" "14 FF FF FF" "19 01 FF"; do
  isotp "$req"
done
kill $DUMP; wait $DUMP
echo "# candump -L vcan0,7E0:7F0 over those reads:"
cat "$tmp/isotp.log"
echo "# the stop still running after the reads: $(kill -0 $RUN 2>/dev/null && echo yes || echo no)"
wait $RUN; echo "# abs-bench run: exit $?, $(grep -o '"stop_time_s": [0-9.]*' "$tmp/run/summary.json")"
rm -rf "$tmp"
