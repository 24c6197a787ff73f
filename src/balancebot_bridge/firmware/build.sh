#!/usr/bin/env bash
# Build the balancebot firmware (Arduino Mega 2560) with Debian's arduino-mk and print its flash
# and RAM use. Fails (exit 1) on any compiler warning in our own files (the Arduino core and Wire
# library are not ours and keep their warnings), exit 3 when the toolchain is missing.
#   bash src/balancebot_bridge/firmware/build.sh        (or: make firmware)
# Environment: BB_FIRMWARE_BUILD_DIR (default <repo>/build/balancebot_firmware), ARDMK_DIR.
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
repo="$(cd "$here/../../.." && pwd)"
sketch="$here/balancebot_fw"
objdir="${BB_FIRMWARE_BUILD_DIR:-$repo/build/balancebot_firmware}"
ardmk="${ARDMK_DIR:-/usr/share/arduino}"

missing=()
for tool in avr-gcc avr-g++ avr-size avr-objcopy make; do
  command -v "$tool" >/dev/null 2>&1 || missing+=("$tool")
done
[ -f "$ardmk/Arduino.mk" ] || missing+=("$ardmk/Arduino.mk (arduino-mk)")
[ -d /usr/share/arduino/hardware/arduino/avr/cores/arduino ] || missing+=("arduino-core-avr")
if [ ${#missing[@]} -gt 0 ]; then
  echo "firmware: toolchain missing: ${missing[*]}" >&2
  echo "firmware: install with: apt-get install gcc-avr avr-libc arduino-core-avr arduino-mk" >&2
  exit 3
fi

mkdir -p "$objdir"
log="$objdir/build.log"
echo "== strict avr-gcc compile of the protocol code (-Wall -Wextra -Werror)"
for src in bbproto bbhold; do
  avr-gcc -mmcu=atmega2560 -std=c99 -Os -Wall -Wextra -Werror -pedantic -c "$sketch/$src.c" \
    -o "$objdir/${src}_strict.o"
done

rm -f "$objdir"/balancebot_fw.ino.o "$objdir"/bbproto.c.o "$objdir"/bbhold.c.o  # always recompile ours: no warning is missed
echo "== arduino-mk build (board mega, atmega2560) -> $objdir"
set +e
make -C "$sketch" --no-print-directory OBJDIR="$objdir" ARDMK_DIR="$ardmk" >"$log" 2>&1
rc=$?
set -e
ours='(balancebot_fw\.ino|bbproto\.[ch]|bbhold\.[ch]|config\.h)(:[0-9]+)+: (warning|error)'
if grep -E "$ours" "$log" >/dev/null; then
  echo "firmware: warnings/errors in our code:" >&2
  grep -E -A3 "$ours" "$log" >&2
  exit 1
fi
if [ $rc -ne 0 ]; then
  tail -40 "$log" >&2
  echo "firmware: arduino-mk build failed (rc $rc); full log: $log" >&2
  exit 1
fi
elf="$(ls "$objdir"/*.elf | head -1)"
hex="${elf%.elf}.hex"
read -r text data bss _ < <(avr-size -A "$elf" | awk '
  $1==".text"{t=$2} $1==".data"{d=$2} $1==".bss"{b=$2} $1==".noinit"{n=$2}
  END{print t+0, d+0, b+n+0}')
flash=$((text + data))
ram=$((data + bss))
# ATmega2560: 256 KiB flash of which the stock bootloader keeps 8 KiB; 8 KiB SRAM.
awk -v f="$flash" -v r="$ram" 'BEGIN{
  printf "firmware: flash %d bytes (%.1f%% of 253952 available), RAM %d bytes static (%.1f%% of 8192)\n",
         f, 100*f/253952, r, 100*r/8192}'
echo "firmware: hex $hex"
