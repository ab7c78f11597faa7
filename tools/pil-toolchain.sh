#!/usr/bin/env bash
# tools/pil-toolchain.sh -- body of `make pil-toolchain`.
#
# Installs (idempotently) the processor-in-the-loop toolchain for PIC18:
#   1. Debian packages: gputils, gpsim (+ gpsim-dev, libglib2.0-dev for the PIL module),
#      frama-c-base + sdcc build deps;
#   2. SDCC with its pic14/pic16 ports, rebuilt from the Debian source package
#      (Debian's binary sdcc has the PIC ports disabled), installed into
#      .toolchain/sdcc-<debian-version>/ (git-ignored);
#   3. PIC18 device headers + libdev*.lib (absent from the DFSG source), generated
#      from gputils' p18fXXXX.inc by tools/pic18_devgen.py into the prefix's
#      share/sdcc/non-free/{include,lib}/pic16, so `--use-non-free` finds them;
#   4. a smoke test (compile + link for every device, run one on gpsim).
# A second run checks stamps and says "up to date" in a few seconds.
#
# Environment knobs:
#   PIL_DEVICES   devices to generate (default "18f4520 18f4431 18f452 18f4550 18f26k22")
#   PIL_JOBS      make -j (default: nproc)
#   PIL_KEEP_BUILD=1  keep the unpacked/built source tree under .toolchain/build
#   PIL_FORCE=1   rebuild sdcc even if the stamp says it is up to date
set -euo pipefail

T0=$(date +%s)
HERE=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
ROOT=$(cd "$HERE/.." && pwd)
TC="$ROOT/.toolchain"
DEVICES=${PIL_DEVICES:-"18f4520 18f4431 18f452 18f4550 18f26k22"}
JOBS=${PIL_JOBS:-$(nproc 2>/dev/null || echo 2)}

say() { printf '[pil-toolchain %3ds] %s\n' "$(( $(date +%s) - T0 ))" "$*"; }
die() { printf '[pil-toolchain] ERROR: %s\n' "$*" >&2; exit 1; }

SUDO=""
if [ "$(id -u)" -ne 0 ]; then
    command -v sudo >/dev/null || die "not root and no sudo: cannot apt-get install"
    SUDO="sudo"
fi
export DEBIAN_FRONTEND=noninteractive

# ---------------------------------------------------------------- 1. packages
# gpsim-dev + libglib2.0-dev: the headers the closed-loop PIL's gpsim module is built against
PKGS=(gputils gpsim gpsim-dev libglib2.0-dev frama-c-base bison flex libboost-dev build-essential
      texinfo zlib1g-dev dpkg-dev xz-utils python3)
missing=()
for p in "${PKGS[@]}"; do
    st=$(dpkg-query -W -f='${Status}' "$p" 2>/dev/null || true)
    [ "$st" = "install ok installed" ] || missing+=("$p")
done
APT_UPDATED=0
apt_update() {
    if [ "$APT_UPDATED" = 0 ]; then
        say "apt-get update"
        $SUDO apt-get update -qq
        APT_UPDATED=1
    fi
}
if [ ${#missing[@]} -gt 0 ]; then
    say "step 1: installing Debian packages: ${missing[*]}"
    apt_update
    $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
else
    say "step 1: Debian packages present (${PKGS[*]})"
fi
for b in gpasm gplink gplib gpsim frama-c gcc g++ make; do
    command -v "$b" >/dev/null || die "$b not found after install"
done

# ---------------------------------------------------------------- 2. sdcc version
sdcc_version() { apt-cache show sdcc 2>/dev/null | sed -n 's/^Version: //p' | head -n1; }
VER=$(sdcc_version)
if [ -z "$VER" ]; then apt_update; VER=$(sdcc_version); fi
[ -n "$VER" ] || die "cannot determine the Debian sdcc version (apt-cache show sdcc)"
PREFIX="$TC/sdcc-$VER"
STAMP_SDCC="$PREFIX/.stamp-sdcc"
STAMP_DEV="$PREFIX/.stamp-devices"
DEVGEN="$HERE/pic18_devgen.py"
DEV_KEY="devgen=$(sha256sum "$DEVGEN" | cut -c1-16) devices=$DEVICES"
mkdir -p "$TC"

# git-ignore .toolchain (the line belongs to this tool; append only if absent: the checked-in
# .gitignore has `/.toolchain`, which also covers a worktree's symlink to a shared toolchain)
if [ -d "$ROOT/.git" ] || git -C "$ROOT" rev-parse >/dev/null 2>&1; then
    if ! grep -qxE '/\.toolchain/?' "$ROOT/.gitignore" 2>/dev/null; then
        say "adding /.toolchain/ to .gitignore"
        if [ -s "$ROOT/.gitignore" ] && [ -n "$(tail -c1 "$ROOT/.gitignore")" ]; then
            echo >> "$ROOT/.gitignore"
        fi
        echo '/.toolchain/' >> "$ROOT/.gitignore"
    fi
fi

sdcc_ok() {
    [ -f "$STAMP_SDCC" ] && [ "$(cat "$STAMP_SDCC")" = "sdcc $VER pic14 pic16" ] &&
        [ -x "$PREFIX/bin/sdcc" ] && [ -f "$PREFIX/share/sdcc/lib/pic16/libsdcc.lib" ]
}

if sdcc_ok && [ "${PIL_FORCE:-0}" != 1 ]; then
    say "step 2: sdcc $VER with pic16 port: up to date ($PREFIX)"
else
    say "step 2: building sdcc $VER (pic14+pic16 ports) from the Debian source package"
    # deb-src: copy the deb822 entries with Types: deb-src (or .list lines deb -> deb-src)
    if ! grep -rqsE '^(Types:.*deb-src|deb-src )' /etc/apt/sources.list /etc/apt/sources.list.d/; then
        if [ -f /etc/apt/sources.list.d/debian.sources ]; then
            say "enabling deb-src (copy of debian.sources with Types: deb-src)"
            sed -E 's/^Types:[[:space:]]*deb$/Types: deb-src/' /etc/apt/sources.list.d/debian.sources |
                $SUDO tee /etc/apt/sources.list.d/pil-deb-src.sources >/dev/null
        elif [ -f /etc/apt/sources.list ]; then
            say "enabling deb-src (copy of sources.list deb lines as deb-src)"
            sed -nE 's/^deb[[:space:]]/deb-src /p' /etc/apt/sources.list |
                $SUDO tee /etc/apt/sources.list.d/pil-deb-src.list >/dev/null
        else
            die "no Debian apt source found to derive a deb-src entry from"
        fi
        APT_UPDATED=0
        apt_update
    elif ! apt-cache showsrc sdcc >/dev/null 2>&1 || [ -z "$(apt-cache showsrc sdcc 2>/dev/null)" ]; then
        APT_UPDATED=0
        apt_update
    fi

    BUILD="$TC/build"
    rm -rf "$BUILD"
    mkdir -p "$BUILD"
    say "apt-get source sdcc=$VER"
    (cd "$BUILD" && apt-get source -qq "sdcc=$VER" >/dev/null 2>&1) ||
        (cd "$BUILD" && apt-get source "sdcc=$VER") || die "apt-get source sdcc failed"
    SRC=$(find "$BUILD" -mindepth 1 -maxdepth 1 -type d -name 'sdcc-*' | head -n1)
    [ -n "$SRC" ] || die "no unpacked source tree in $BUILD"

    say "patching the DFSG source: drop non-free deps, fix autotools timestamps, skip pic14 device lib"
    # (a) the pic16 lib Makefile.in list the removed non-free/*.ac as aclocal deps
    sed -i -E '/non-free\/lib\/pic16\/(supported-devices|processors)\.ac/d' \
        "$SRC"/device/lib/pic16/Makefile.in "$SRC"/device/lib/pic16/*/Makefile.in
    # (b) config.h.in is older than configure.ac in the tarball -> make wants autoheader.
    #     Give the generated files strictly increasing timestamps.
    for d in "$SRC/device/lib/pic14" "$SRC/device/lib/pic16"; do
        find "$d" -name configure.ac -exec touch -d '2022-01-01 00:00:00' {} +
        find "$d" -name aclocal.m4   -exec touch -d '2022-01-01 00:00:01' {} +
        find "$d" -name configure    -exec touch -d '2022-01-01 00:00:02' {} +
        find "$d" -name config.h.in  -exec touch -d '2022-01-01 00:00:03' {} +
        find "$d" -name Makefile.in  -exec touch -d '2022-01-01 00:00:04' {} +
    done
    # (c) the pic14 libc needs the removed non-free pic16f*.h headers: do not build
    #     the pic14 device library (the pic14 compiler port is still built).
    sed -i "s/grep '^pic14\$\$' \$(top_builddir)\/ports.build/false/" "$SRC/device/lib/Makefile.in"

    OFF=()
    for p in mcs51 z80 z180 r2k r2ka r3ka sm83 tlcs90 ez80_z80 z80n ds390 ds400 \
             hc08 s08 stm8 pdk13 pdk14 pdk15 mos6502; do
        OFF+=("--disable-$p-port")
    done
    say "configure (ports: pic14 pic16; ucsim and non-free off) -> $PREFIX"
    (cd "$SRC" && CFLAGS="-O2" CXXFLAGS="-O2" ./configure --prefix="$PREFIX" "${OFF[@]}" \
        --enable-pic14-port --enable-pic16-port --disable-ucsim --disable-non-free \
        > "$BUILD/configure.log" 2>&1) || { tail -30 "$BUILD/configure.log"; die "configure failed (log: $BUILD/configure.log)"; }
    say "make -j$JOBS (compiler, sdcpp, sdbinutils, pic16 libraries; a few minutes)"
    (cd "$SRC" && make -j"$JOBS" > "$BUILD/make.log" 2>&1) ||
        { tail -30 "$BUILD/make.log"; die "make failed (log: $BUILD/make.log)"; }
    [ -f "$SRC/device/lib/build/pic16/libsdcc.lib" ] ||
        { grep -n 'Error\|\*\*\*' "$BUILD/make.log" | tail -20; die "pic16 libraries were not built (log: $BUILD/make.log)"; }
    say "make install"
    rm -rf "$PREFIX"
    (cd "$SRC" && make install > "$BUILD/install.log" 2>&1) ||
        { tail -30 "$BUILD/install.log"; die "make install failed"; }
    "$PREFIX/bin/sdcc" -v | head -n1
    "$PREFIX/bin/sdcc" -v | grep -q pic16 || die "installed sdcc has no pic16 port"
    echo "sdcc $VER pic14 pic16" > "$STAMP_SDCC"
    rm -f "$STAMP_DEV"
    if [ "${PIL_KEEP_BUILD:-0}" != 1 ]; then
        cp "$BUILD"/*.log "$PREFIX/" 2>/dev/null || true
        rm -rf "$BUILD"
    fi
fi

# ---------------------------------------------------------------- 3. device files
NF_INC="$PREFIX/share/sdcc/non-free/include/pic16"
NF_LIB="$PREFIX/share/sdcc/non-free/lib/pic16"
if [ -f "$STAMP_DEV" ] && [ "$(cat "$STAMP_DEV")" = "$DEV_KEY" ]; then
    say "step 3: device headers/libraries ($DEVICES): up to date"
else
    say "step 3: generating device headers + libdev for: $DEVICES"
    python3 "$DEVGEN" --incdir "$NF_INC" --libdir "$NF_LIB" $DEVICES
    rm -f "$PREFIX/.stamp-smoke"
    echo "$DEV_KEY" > "$STAMP_DEV"
fi

# ---------------------------------------------------------------- 4. smoke test
if [ -f "$PREFIX/.stamp-smoke" ] && [ "$(cat "$PREFIX/.stamp-smoke")" = "$DEV_KEY" ]; then
    say "step 4: smoke test: up to date"
else
    say "step 4: smoke test (compile+link for each device, run 18f4520 on gpsim)"
    SM=$(mktemp -d)
    trap 'rm -rf "$SM"' EXIT
    cat > "$SM/smoke.c" <<'EOF'
#include <pic18fregs.h>
#include <stdint.h>
#if defined(__18f4520) || defined(__18f4550)
#pragma config WDT=OFF, XINST=OFF
#elif defined(__18f452)
#pragma config WDT=OFF
#elif defined(__18f26k22)
#pragma config WDTEN=OFF, XINST=OFF
#elif defined(__18f4431)
#pragma config WDTEN=OFF
#endif
volatile int32_t smoke_out;
volatile __code uint8_t smoke_rom[2] = {0x12, 0x34};
void done(void) { smoke_out += 0; }
void main(void) {
    int16_t a = 1000, b = 503;
    const uint8_t *gp = (const uint8_t *)smoke_rom;   /* generic pointer -> gptrget */
    T1CONbits.TMR1ON = 1;
    smoke_out = (int32_t)a * (int32_t)b + gp[1] - 0x34;
    done();
    for (;;) ;
}
EOF
    for d in $DEVICES; do
        mkdir -p "$SM/$d"
        (cd "$SM/$d" && "$PREFIX/bin/sdcc" -mpic16 -p"$d" --use-non-free --noinvariant -Wa,-w1 \
            -Wl,-m --use-crt=crt0i.o ../smoke.c > smoke.log 2>&1 && [ -f smoke.hex ]) ||
            { cat "$SM/$d/smoke.log"; die "smoke test: compile/link for $d failed"; }
        echo "  $d: compiled and linked ($(grep -c . "$SM/$d/smoke.hex") hex lines)"
    done
    if [[ " $DEVICES " == *" 18f4520 "* ]]; then
        out=$(python3 "$HERE/pil/gpsim_run.py" "$SM/18f4520/smoke.cod" --int32 smoke_out) ||
            die "smoke test: gpsim run failed"
        echo "$out"
        echo "$out" | grep -q 'smoke_out = \[503000\]' || die "smoke test: wrong result on gpsim"
    fi
    echo "$DEV_KEY" > "$PREFIX/.stamp-smoke"
fi

# env file for other scripts (tools/pil-env.sh sources it)
cat > "$TC/pil-env.generated.sh" <<EOF
# generated by tools/pil-toolchain.sh -- do not edit
PIL_SDCC_VERSION='$VER'
PIL_SDCC_PREFIX='$PREFIX'
EOF
say "done: SDCC=$PREFIX/bin/sdcc  (source tools/pil-env.sh for flags); total $(( $(date +%s) - T0 )) s"
