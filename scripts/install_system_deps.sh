#!/usr/bin/env bash
# System libraries for SAPIEN rendering and LeRobot video decoding on Debian:
# - a Vulkan driver: with no NVIDIA driver, Mesa's CPU driver (lavapipe) >= 24.3, which has
#   VK_KHR_external_semaphore_fd (Debian 12 ships 22.3, so take it from bookworm-backports);
# - FFmpeg shared libraries for torchcodec.
# Does nothing when everything is already installed.
set -euo pipefail

SUDO=""
[ "$(id -u)" = 0 ] || SUDO="sudo"
codename=$(. /etc/os-release && echo "${VERSION_CODENAME:-}")

# the installed version of a package, or nothing (dpkg-query fails for a package it never saw)
installed_version() { { dpkg-query -W -f='${db:Status-Status} ${Version}' "$1" 2>/dev/null || true; } | awk '$1=="installed"{print $2}'; }

apt_updated=0
apt_install() {
    [ "$apt_updated" = 1 ] || { $SUDO apt-get update -qq; apt_updated=1; }
    DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends "$@" >/dev/null
}

if command -v nvidia-smi >/dev/null 2>&1 && nvidia-smi -L >/dev/null 2>&1; then
    echo "system: NVIDIA driver found; using its Vulkan driver"
    [ -n "$(installed_version libvulkan1)" ] || apt_install libvulkan1
else
    mesa=$(installed_version mesa-vulkan-drivers)
    if [ -z "$mesa" ] || dpkg --compare-versions "$mesa" lt 24.3; then
        if [ "$codename" = bookworm ]; then
            list=/etc/apt/sources.list.d/bookworm-backports.sources
            [ -f "$list" ] || printf '%s\n' "Types: deb" "URIs: http://deb.debian.org/debian" \
                "Suites: bookworm-backports" "Components: main" \
                "Signed-By: /usr/share/keyrings/debian-archive-keyring.gpg" | $SUDO tee "$list" >/dev/null
            apt_updated=0
            apt_install -t bookworm-backports mesa-vulkan-drivers libvulkan1
        else
            apt_install mesa-vulkan-drivers libvulkan1
        fi
        echo "system: installed Mesa Vulkan $(installed_version mesa-vulkan-drivers) (CPU rendering)"
    fi
fi

if [ "$codename" = bookworm ]; then
    ffmpeg_libs="libavcodec59 libavformat59 libavutil57 libswscale6 libavdevice59 libavfilter8"
else
    ffmpeg_libs="ffmpeg"
fi
missing=""
for pkg in $ffmpeg_libs; do [ -n "$(installed_version "$pkg")" ] || missing="$missing $pkg"; done
[ -z "$missing" ] || { apt_install $missing; echo "system: installed$missing"; }
