#!/usr/bin/env bash
# Installs a dexrig rig: binaries, systemd units, configs, the udev rule, the iceoryx2 config,
# the tmpfiles entry for iceoryx2's folder, and the dexrig system user.
#
#   systemd/install.sh [--prefix DIR] [--bindir-from DIR] [--dry-run]
#
#   --prefix DIR       install under DIR instead of / (a staging or test tree): every path
#                      below gets DIR in front, the units point at DIR's binaries and configs,
#                      and the system's users, systemd and udev are left alone
#   --bindir-from DIR  take dexrig, dexrig-fitd and dexrig-capture from DIR
#                      (default: target/release of this checkout)
#   --dry-run          print what would be done; write nothing
#
# What goes where (under --prefix, default /):
#   usr/local/bin/{dexrig,dexrig-fitd,dexrig-capture}                  0755
#   etc/systemd/system/{dexrig.target,dexrig-fitd.service,dexrig-capture@.service}
#   etc/dexrig/{rig,fitd,iceoryx2}.toml    from the examples, only when absent: an existing
#                                          (edited) one is never overwritten
#   etc/udev/rules.d/99-dexrig-realsense.rules
#   etc/tmpfiles.d/dexrig.conf             /tmp/iceoryx2, owned by dexrig, created at boot
#   usr/local/share/doc/dexrig/            README.md and the shipped configs, for comparison
# and, with prefix /, a system group dexrig and a system user dexrig (home /var/lib/dexrig,
# no login) in groups dexrig and video; then systemctl daemon-reload, udevadm reload/trigger
# and systemd-tmpfiles --create, where those tools are present.
#
# Idempotent: a second run changes nothing (files are compared before they are written).
set -euo pipefail

here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
repo="$(cd "$here/.." && pwd)"

prefix="/"
bindir_from="$repo/target/release"
dry_run=0

usage() { sed -n '2,/^set -euo/p' "${BASH_SOURCE[0]}" | sed '$d; s/^# \{0,1\}//'; }
die() { echo "install.sh: error: $*" >&2; exit 1; }

while [ $# -gt 0 ]; do
  case "$1" in
    --prefix) [ $# -ge 2 ] || die "--prefix needs a folder"; prefix="$2"; shift 2 ;;
    --prefix=*) prefix="${1#--prefix=}"; shift ;;
    --bindir-from) [ $# -ge 2 ] || die "--bindir-from needs a folder"; bindir_from="$2"; shift 2 ;;
    --bindir-from=*) bindir_from="${1#--bindir-from=}"; shift ;;
    --dry-run) dry_run=1; shift ;;
    -h|--help) usage; exit 0 ;;
    *) die "unknown argument '$1' (see --help)" ;;
  esac
done

[ -n "$prefix" ] || die "--prefix is empty"
case "$prefix" in
  *[[:space:]]*|*'|'*|*'&'*|*'\'*|*'%'*) die "--prefix '$prefix': no spaces, '|', '&', '\\' or '%' (the units name paths under it)" ;;
esac
# Absolute, without a trailing slash ("" for /), without resolving symlinks.
case "$prefix" in /*) ;; *) prefix="$PWD/$prefix" ;; esac
prefix="$(printf '%s' "$prefix" | sed -e 's|/\{2,\}|/|g' -e 's|/\.$||' -e 's|/$||')"
root="$prefix"   # "" means the real system
system=0; [ -z "$root" ] && system=1

if [ "$system" = 1 ] && [ "$dry_run" = 0 ] && [ "$(id -u)" != 0 ]; then
  die "installing into / needs root (sudo $0), or give --prefix DIR (or --dry-run)"
fi

bins=(dexrig dexrig-fitd dexrig-capture)
for b in "${bins[@]}"; do
  [ -x "$bindir_from/$b" ] || die "$bindir_from/$b: missing or not executable; build with: cargo build --release --locked --workspace --bins (or give --bindir-from DIR)"
done
for f in dexrig.target dexrig-fitd.service dexrig-capture@.service rig.example.toml \
         fitd.example.toml iceoryx2.toml 99-dexrig-realsense.rules dexrig-tmpfiles.conf; do
  [ -f "$here/$f" ] || die "$here/$f: missing from this checkout"
done

changed=0
say() { echo "install.sh: $*"; }
act() {  # act DESCRIPTION COMMAND...: run it, or only print it under --dry-run
  local what="$1"; shift
  if [ "$dry_run" = 1 ]; then say "would $what"; else say "$what"; "$@"; fi
  changed=$((changed + 1))
}

# mkdir_p DIR MODE (parents too; each folder reported once, also under --dry-run)
declare -A made_dirs=()
mkdir_p() {
  if [ -d "$1" ] || [ -n "${made_dirs[$1]:-}" ]; then return 0; fi
  made_dirs[$1]=1
  act "create $1/" install -d -m "$2" "$1"
}

# put SRC DST MODE: install SRC as DST unless DST already has the same content and mode.
put() {
  local src="$1" dst="$2" mode="$3"
  if [ -f "$dst" ] && cmp -s "$src" "$dst"; then
    if [ "$(stat -c %a "$dst")" != "${mode#0}" ]; then
      act "chmod $mode $dst" chmod "$mode" "$dst"
    fi
    return 0
  fi
  mkdir_p "$(dirname "$dst")" 0755
  if [ -e "$dst" ]; then act "update $dst" install -m "$mode" "$src" "$dst"
  else act "install $dst" install -m "$mode" "$src" "$dst"; fi
}

# put_config SRC DST: a config the admin edits: installed only when absent.
put_config() {
  local src="$1" dst="$2"
  if [ -e "$dst" ]; then
    if ! cmp -s "$src" "$dst"; then
      say "kept $dst (differs from the shipped $(basename "$src"); compare with $root/usr/local/share/doc/dexrig/$(basename "$src"))"
    fi
    return 0
  fi
  put "$src" "$dst" 0644
}

tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT

# The units name /usr/local/bin, /etc/dexrig, /etc/tmpfiles.d and the doc folder: under a
# prefix they point at the prefix's copies instead.
render_unit() {
  sed -e "s|/usr/local/bin/|$root/usr/local/bin/|g" \
      -e "s|/etc/dexrig/|$root/etc/dexrig/|g" \
      -e "s|/etc/tmpfiles.d/|$root/etc/tmpfiles.d/|g" \
      -e "s|file:///usr/local/share/doc/dexrig/|file://$root/usr/local/share/doc/dexrig/|g" \
      "$1" > "$2"
}

say "installing into ${root:-/} from $repo (binaries from $bindir_from)$( [ "$dry_run" = 1 ] && echo ', dry run: nothing is written')"

for b in "${bins[@]}"; do
  put "$bindir_from/$b" "$root/usr/local/bin/$b" 0755
done

for u in dexrig.target dexrig-fitd.service dexrig-capture@.service; do
  render_unit "$here/$u" "$tmp/$u"
  put "$tmp/$u" "$root/etc/systemd/system/$u" 0644
done

mkdir_p "$root/etc/dexrig" 0755
put_config "$here/rig.example.toml" "$root/etc/dexrig/rig.toml"
put_config "$here/fitd.example.toml" "$root/etc/dexrig/fitd.toml"
put_config "$here/iceoryx2.toml" "$root/etc/dexrig/iceoryx2.toml"

put "$here/99-dexrig-realsense.rules" "$root/etc/udev/rules.d/99-dexrig-realsense.rules" 0644
put "$here/dexrig-tmpfiles.conf" "$root/etc/tmpfiles.d/dexrig.conf" 0644

doc="$root/usr/local/share/doc/dexrig"
[ -f "$repo/README.md" ] && put "$repo/README.md" "$doc/README.md" 0644
put "$here/rig.example.toml" "$doc/rig.example.toml" 0644
put "$here/fitd.example.toml" "$doc/fitd.example.toml" 0644
put "$here/iceoryx2.toml" "$doc/iceoryx2.toml" 0644

# The service user: only on the real system.
if [ "$system" = 0 ]; then
  say "user: not touched under --prefix (on /: system group dexrig, system user dexrig in groups dexrig and video)"
else
  getent group video >/dev/null || act "create system group video" groupadd --system video
  getent group dexrig >/dev/null || act "create system group dexrig" groupadd --system dexrig
  if ! getent passwd dexrig >/dev/null; then
    nologin="$(command -v nologin || echo /usr/sbin/nologin)"
    act "create system user dexrig (groups dexrig, video; home /var/lib/dexrig; no login)" \
      useradd --system --gid dexrig --groups video --home-dir /var/lib/dexrig --no-create-home \
      --shell "$nologin" --comment "dexrig capture rig" dexrig
  elif ! id -nG dexrig | tr ' ' '\n' | grep -qx video; then
    act "add user dexrig to group video" usermod -a -G video dexrig
  fi
fi

# Tell the running system, where there is one.
if [ "$system" = 1 ] && [ "$changed" -gt 0 ]; then
  if command -v systemctl >/dev/null && [ -d /run/systemd/system ]; then
    act "systemctl daemon-reload" systemctl daemon-reload
  fi
  if command -v systemd-tmpfiles >/dev/null; then
    act "systemd-tmpfiles --create /etc/tmpfiles.d/dexrig.conf" systemd-tmpfiles --create /etc/tmpfiles.d/dexrig.conf
  fi
  if command -v udevadm >/dev/null && [ -d /run/udev ]; then
    act "udevadm control --reload" udevadm control --reload
    act "udevadm trigger --subsystem-match=video4linux" udevadm trigger --subsystem-match=video4linux
  fi
fi

if [ "$dry_run" = 1 ]; then
  say "dry run: $changed change(s) would be made"
elif [ "$changed" = 0 ]; then
  say "nothing to do: ${root:-/} is up to date"
else
  say "done: $changed change(s)"
fi
if [ "$system" = 1 ] && [ "$dry_run" = 0 ]; then
  cat <<EOF
Next: put the calibration next to /etc/dexrig/rig.toml, list the cameras in it, then
  systemctl enable --now dexrig.target                 # the daemon
  systemctl enable --now dexrig-capture@<serial>       # one per camera
  systemctl status dexrig-fitd                         # STATUS: sets/s, latency, cameras
EOF
fi
