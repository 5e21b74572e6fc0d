#!/usr/bin/env bash
# Installs libomm_bridge after `cargo build --release -p omm-bridge-capi`
# (or `cargo build --release`, which builds it too):
#
#   plant/capi/install.sh [PREFIX]        (default /usr/local)
#
#   PREFIX/lib/libomm_bridge.so, PREFIX/lib/libomm_bridge.a
#   PREFIX/include/omm/omm_bridge.h, omm_bridge.hpp, omm_abi.h
#   PREFIX/lib/pkgconfig/omm_bridge.pc      (from omm_bridge.pc.in)
#
# LIBDIR=... selects another build directory than target/release; DESTDIR
# is prepended to every installed path (packaging), not to the .pc contents.
set -euo pipefail
here=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
root=$(cd "$here/../.." && pwd)
prefix=${1:-/usr/local}
build=${LIBDIR:-$root/target/release}
dest=${DESTDIR:-}
for f in libomm_bridge.so libomm_bridge.a; do
  [ -f "$build/$f" ] || { echo "install.sh: $build/$f is missing: run 'cargo build --release -p omm-bridge-capi' first" >&2; exit 1; }
done
version=$(sed -n 's/^version = "\(.*\)"/\1/p' "$root/Cargo.toml" | head -n 1)
install -d "$dest$prefix/lib/pkgconfig" "$dest$prefix/include/omm"
install -m 0755 "$build/libomm_bridge.so" "$dest$prefix/lib/"
install -m 0644 "$build/libomm_bridge.a" "$dest$prefix/lib/"
install -m 0644 "$here/include/omm_bridge.h" "$here/include/omm_bridge.hpp" \
  "$root/shared/include/omm_abi.h" "$dest$prefix/include/omm/"
sed -e "s|@PREFIX@|$prefix|" -e "s|@LIBDIR@|$prefix/lib|" \
  -e "s|@INCLUDEDIR@|$prefix/include|" -e "s|@VERSION@|$version|" \
  "$here/omm_bridge.pc.in" >"$dest$prefix/lib/pkgconfig/omm_bridge.pc"
# A system prefix: refresh the loader's cache (the .pc's rpath covers the rest).
if [ -z "$dest" ] && [ "$(id -u)" = 0 ] && command -v ldconfig >/dev/null 2>&1; then
  ldconfig || true
fi
echo "installed libomm_bridge $version under $dest$prefix"
