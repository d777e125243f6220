#!/bin/sh
# Run a bare-metal ELF on QEMU's mps2-an386 (Cortex-M4F) and return its exit status.
#
#   run_qemu.sh [-t SECONDS] [-i] firmware.elf
#     -t SECONDS  wall-clock timeout (default 60); on timeout the status is 124
#     -i          deterministic instruction counting: -icount shift=0
#                 (1 guest instruction == 1 ns of virtual time)
#
# The firmware reports through semihosting (SYS_WRITE0) and ends with
# SYS_EXIT_EXTENDED(ADP_Stopped_ApplicationExit, code): QEMU then exits with
# `code`, so this script's status is the firmware's main() return value.
# Env: QEMU (default qemu-system-arm).
set -u
QEMU=${QEMU:-qemu-system-arm}
TIMEOUT=60
ICOUNT=
while getopts "t:i" opt; do
    case $opt in
        t) TIMEOUT=$OPTARG ;;
        i) ICOUNT="-icount shift=0" ;;
        *) echo "usage: $0 [-t SECONDS] [-i] firmware.elf" >&2; exit 2 ;;
    esac
done
shift $((OPTIND - 1))
[ $# -eq 1 ] || { echo "usage: $0 [-t SECONDS] [-i] firmware.elf" >&2; exit 2; }
ELF=$1
[ -f "$ELF" ] || { echo "$0: no such file: $ELF" >&2; exit 2; }
command -v "$QEMU" >/dev/null 2>&1 || { echo "$0: $QEMU not found" >&2; exit 127; }

# stdin from /dev/null: -nographic puts the serial/monitor mux on stdio.
# QEMU writes semihosting output (target=native) to its *stderr*: merged into stdout.
# shellcheck disable=SC2086
timeout -k 5 "$TIMEOUT" "$QEMU" -M mps2-an386 -nographic \
    -semihosting-config enable=on,target=native $ICOUNT \
    -kernel "$ELF" </dev/null 2>&1
rc=$?
if [ $rc -eq 124 ]; then
    echo "$0: TIMEOUT after ${TIMEOUT}s running $ELF" >&2
fi
exit $rc
