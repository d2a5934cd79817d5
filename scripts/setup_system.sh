#!/usr/bin/env bash
# Installs the system packages manilong-ms needs on Debian 12 (as root): the Vulkan loader and
# Mesa lavapipe 25.x from bookworm-backports (SAPIEN rejects the stock 22.3 lavapipe), ffmpeg for
# videos, the GL/EGL, libusb and libudev libraries open3d-cpu links. Idempotent: does nothing when
# everything is already there.
set -euo pipefail
need=()
dpkg -s libvulkan1 >/dev/null 2>&1 || need+=(libvulkan1)
ver=$(dpkg-query -W -f='${Version}' mesa-vulkan-drivers 2>/dev/null || true)
case "$ver" in 2[4-9].*) ;; *) need+=(mesa-vulkan-drivers) ;; esac
dpkg -s ffmpeg >/dev/null 2>&1 || need+=(ffmpeg)
dpkg -s libgl1 >/dev/null 2>&1 || need+=(libgl1)
dpkg -s libegl1 >/dev/null 2>&1 || need+=(libegl1)
# open3d-cpu's library links libusb and libudev besides GL/EGL
dpkg -s libusb-1.0-0 >/dev/null 2>&1 || need+=(libusb-1.0-0)
dpkg -s libudev1 >/dev/null 2>&1 || need+=(libudev1)
[ ${#need[@]} -eq 0 ] && exit 0
if [ "$(id -u)" != 0 ]; then
  echo "manilong-ms setup: missing system packages ${need[*]}; run 'make setup' as root" >&2
  exit 1
fi
src=/etc/apt/sources.list.d/bookworm-backports.sources
if [ ! -f "$src" ]; then
  mirror=$(grep -h -m1 '^URIs:' /etc/apt/sources.list.d/debian.sources 2>/dev/null | awk '{print $2}')
  mirror=${mirror:-http://deb.debian.org/debian}
  printf 'Types: deb\nURIs: %s\nSuites: bookworm-backports\nComponents: main\nSigned-By: /usr/share/keyrings/debian-archive-keyring.gpg\n' "$mirror" > "$src"
fi
export DEBIAN_FRONTEND=noninteractive
apt-get update -qq
apt-get install -y -qq -t bookworm-backports mesa-vulkan-drivers libvulkan1
apt-get install -y -qq ffmpeg libgl1 libegl1 libusb-1.0-0 libudev1
