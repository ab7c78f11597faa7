# tools/pil-env.sh -- source me (bash/sh) after `make pil-toolchain`.
#
#   . tools/pil-env.sh            # sets the variables below, returns 1 if no toolchain
#   bash tools/pil-env.sh         # prints them as KEY=VALUE lines (for make: $(shell ...))
#
# Variables:
#   PIL_SDCC_PREFIX  .toolchain/sdcc-<debian-version>
#   SDCC             $PIL_SDCC_PREFIX/bin/sdcc
#   SDCC_PIC16_FLAGS flags that work for PIC18 (add -p18f4520 / -p18f4431):
#                      -mpic16 --use-non-free --noinvariant -Wa,-w1 -Wl,-m --use-crt=crt0i.o
#                    --use-non-free: device headers + libdev from tools/pic18_devgen.py live
#                      in the prefix's share/sdcc/non-free/ tree;
#                    --noinvariant: sdcc 4.2.0 hoists `acc = 0` out of an outer loop otherwise;
#                    -Wa,-w1: silence gpasm's "default destination" messages;
#                    -Wl,-m: write the .map that tools/pil/gpsim_run.py reads;
#                    --use-crt=crt0i.o: start-up that initialises data but does not
#                      clear RAM (the default crt0iz clears past the 4520's RAM and stops gpsim).
#                    Globals are then NOT zeroed: initialise them in main().
#   SDCC_PIC16_INC   explicit include dirs (-I...), for tools that do not use --use-non-free
#   SDCC_PIC16_LIB   explicit library dirs (-L...)
#   GPSIM            gpsim binary
#   PIL_GPSIM_RUN    python3 script: run a .cod on gpsim, read symbols (tools/pil/gpsim_run.py)
#
# Compile+link in one step (outputs go to the current directory):
#   cd build && "$SDCC" $SDCC_PIC16_FLAGS -p18f4520 -I"$PIL_DIR" ../prog.c
# Separate compile + link:
#   "$SDCC" $SDCC_PIC16_FLAGS -p18f4520 -c a.c ; "$SDCC" $SDCC_PIC16_FLAGS -p18f4520 a.o b.o
# (sdcc calls gplink with libdev18f4520.lib, libsdcc.lib and the 18f4520_g.lkr script.)

_pil_here=$(cd "$(dirname "${BASH_SOURCE[0]:-$0}")" && pwd)
_pil_root=$(cd "$_pil_here/.." && pwd)
PIL_SDCC_PREFIX=""
if [ -f "$_pil_root/.toolchain/pil-env.generated.sh" ]; then
    . "$_pil_root/.toolchain/pil-env.generated.sh"
fi
if [ -z "$PIL_SDCC_PREFIX" ] || [ ! -x "$PIL_SDCC_PREFIX/bin/sdcc" ]; then
    for _d in "$_pil_root"/.toolchain/sdcc-*/; do
        [ -x "${_d}bin/sdcc" ] && PIL_SDCC_PREFIX=${_d%/}
    done
fi
PIL_DIR="$_pil_here/pil"
SDCC="$PIL_SDCC_PREFIX/bin/sdcc"
SDCC_PIC16_FLAGS="-mpic16 --use-non-free --noinvariant -Wa,-w1 -Wl,-m --use-crt=crt0i.o"
SDCC_PIC16_INC="-I$PIL_SDCC_PREFIX/share/sdcc/include/pic16 -I$PIL_SDCC_PREFIX/share/sdcc/non-free/include/pic16"
SDCC_PIC16_LIB="-L$PIL_SDCC_PREFIX/share/sdcc/lib/pic16 -L$PIL_SDCC_PREFIX/share/sdcc/non-free/lib/pic16"
GPSIM=$(command -v gpsim || echo gpsim)
PIL_GPSIM_RUN="$PIL_DIR/gpsim_run.py"
export PIL_SDCC_PREFIX PIL_DIR SDCC SDCC_PIC16_FLAGS SDCC_PIC16_INC SDCC_PIC16_LIB GPSIM PIL_GPSIM_RUN
unset _pil_here _pil_root _d

# executed (not sourced): print KEY=VALUE
if [ "${BASH_SOURCE[0]:-}" = "${0}" ]; then
    for _v in PIL_SDCC_PREFIX PIL_DIR SDCC SDCC_PIC16_FLAGS SDCC_PIC16_INC SDCC_PIC16_LIB GPSIM PIL_GPSIM_RUN; do
        eval "printf '%s=%s\n' \"\$_v\" \"\$$_v\""
    done
    [ -x "$SDCC" ] || { echo "pil-env: no toolchain, run: make pil-toolchain" >&2; exit 1; }
    exit 0
fi
[ -x "$SDCC" ] || { echo "pil-env: no toolchain, run: make pil-toolchain" >&2; return 1; }
