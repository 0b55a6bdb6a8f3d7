#!/bin/sh
# Installs the wheelchair on this machine (run as root on the robot):
#   - builds every binary in release (cargo build --release --workspace --bins),
#   - installs them to $PREFIX/bin (default /usr/local/bin), the test-only probe excepted,
#   - installs the configs to $CONFDIR/config (default /etc/wheelchair/config) and the worlds
#     to $CONFDIR/worlds; an existing robot.toml or sim.toml is kept (robot-specific edits),
#     the new one is written next to it as *.toml.new,
#   - installs the systemd unit, the udev rules, the service user (sysusers.d) and
#     /etc/profile.d/wheelchair.sh (where the `wheelchair` commands find the unit's IPC files),
#     and checks the unit with `systemd-analyze verify`.
#
# Usage: deploy/install.sh [--no-build] [--bin-dir DIR]
#   --no-build     do not build; take the binaries from target/release (or --bin-dir)
#   --bin-dir DIR  take the binaries from DIR
# Environment: PREFIX (/usr/local), CONFDIR (/etc/wheelchair), UNITDIR (/etc/systemd/system),
#   UDEVDIR (/etc/udev/rules.d), SYSUSERSDIR (/usr/lib/sysusers.d), PROFILEDIR
#   (/etc/profile.d), DESTDIR (a staging root:
#   files go below it and nothing on the running system is touched: no users, no udev reload,
#   no daemon-reload).
set -eu

repo=$(cd "$(dirname "$0")/.." && pwd)
PREFIX=${PREFIX:-/usr/local}
CONFDIR=${CONFDIR:-/etc/wheelchair}
UNITDIR=${UNITDIR:-/etc/systemd/system}
UDEVDIR=${UDEVDIR:-/etc/udev/rules.d}
SYSUSERSDIR=${SYSUSERSDIR:-/usr/lib/sysusers.d}
PROFILEDIR=${PROFILEDIR:-/etc/profile.d}
DESTDIR=${DESTDIR:-}
build=1
bindir=""
while [ $# -gt 0 ]; do
    case "$1" in
        --no-build) build=0 ;;
        --bin-dir) shift; bindir=${1:?--bin-dir needs a directory}; build=0 ;;
        -h|--help) sed -n '2,20p' "$0"; exit 0 ;;
        *) echo "install.sh: unknown option $1 (see --help)" >&2; exit 2 ;;
    esac
    shift
done

binaries="wheelchair wheelchair-world wheelchair-actuator wheelchair-sensor wheelchair-mapper
wheelchair-localizer wheelchair-planner wheelchair-controller wheelchair-console"

if [ "$build" = 1 ]; then
    echo "building (release)"
    (cd "$repo" && cargo build --release --locked --workspace --bins)
fi
if [ -z "$bindir" ]; then
    bindir=${CARGO_TARGET_DIR:-$repo/target}/release
fi
for b in $binaries; do
    [ -x "$bindir/$b" ] || { echo "install.sh: $bindir/$b not found (build first)" >&2; exit 1; }
done

echo "installing binaries to $DESTDIR$PREFIX/bin"
install -d "$DESTDIR$PREFIX/bin"
for b in $binaries; do
    install -m 0755 "$bindir/$b" "$DESTDIR$PREFIX/bin/$b"
done

echo "installing configs and worlds to $DESTDIR$CONFDIR"
install -d "$DESTDIR$CONFDIR/config" "$DESTDIR$CONFDIR/worlds"
for c in robot.toml sim.toml; do
    dst="$DESTDIR$CONFDIR/config/$c"
    if [ -e "$dst" ] && ! cmp -s "$repo/deploy/config/$c" "$dst"; then
        install -m 0644 "$repo/deploy/config/$c" "$dst.new"
        echo "  kept $dst (yours); the new one is $dst.new: compare them"
    else
        install -m 0644 "$repo/deploy/config/$c" "$dst"
    fi
done
for w in "$repo"/deploy/worlds/*.yaml "$repo"/deploy/worlds/*.pgm; do
    [ -e "$w" ] && install -m 0644 "$w" "$DESTDIR$CONFDIR/worlds/"
done

echo "installing the unit, udev rules, service user and docs"
unit="$DESTDIR$UNITDIR/wheelchair.service"
install -d "$DESTDIR$UNITDIR" "$DESTDIR$UDEVDIR" "$DESTDIR$SYSUSERSDIR" \
    "$DESTDIR$PREFIX/share/doc/wheelchair" "$DESTDIR$PROFILEDIR"
# The unit names the default paths; follow PREFIX and CONFDIR when they differ.
sed -e "s#/usr/local/bin/#$PREFIX/bin/#g" -e "s#/etc/wheelchair/#$CONFDIR/#g" \
    "$repo/deploy/systemd/wheelchair.service" > "$unit"
chmod 0644 "$unit"
install -m 0644 "$repo/deploy/udev/99-wheelchair.rules" "$DESTDIR$UDEVDIR/99-wheelchair.rules"
install -m 0644 "$repo/deploy/sysusers/wheelchair.conf" "$DESTDIR$SYSUSERSDIR/wheelchair.conf"
install -m 0644 "$repo/deploy/README.md" "$DESTDIR$PREFIX/share/doc/wheelchair/README.md"
install -m 0644 "$repo/deploy/profile.d/wheelchair.sh" "$DESTDIR$PROFILEDIR/wheelchair.sh"

echo "checking the unit with systemd-analyze verify"
if command -v systemd-analyze >/dev/null 2>&1; then
    check=$unit
    if [ -n "$DESTDIR" ]; then
        # verify checks that ExecStart exists: point it into the staging root.
        check=$(mktemp -d)/wheelchair.service
        sed "s#$PREFIX/bin/#$DESTDIR$PREFIX/bin/#g" "$unit" > "$check"
    fi
    out=$(systemd-analyze verify --man=no "$check" 2>&1) || { echo "$out" >&2; exit 1; }
    if echo "$out" | grep -q wheelchair; then echo "$out" >&2; exit 1; fi
else
    echo "  systemd-analyze not installed: unit not verified" >&2
fi

if [ -z "$DESTDIR" ]; then
    echo "creating the service user and reloading udev and systemd"
    if command -v systemd-sysusers >/dev/null 2>&1; then
        systemd-sysusers "$SYSUSERSDIR/wheelchair.conf"
    elif ! id wheelchair >/dev/null 2>&1; then
        useradd --system --home-dir /var/lib/wheelchair --shell /usr/sbin/nologin \
            --groups dialout wheelchair
    fi
    udevadm control --reload && udevadm trigger --subsystem-match=tty || true
    systemctl daemon-reload
    echo "done. Enable and start: systemctl enable --now wheelchair; watch: journalctl -fu wheelchair"
else
    echo "done (staged below $DESTDIR)"
fi
