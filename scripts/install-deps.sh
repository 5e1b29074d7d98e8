#!/usr/bin/env bash
# Installs the system packages soundtap builds against, only those that are missing (idempotent).
#   pkg-config, libasound2-dev  - cpal's ALSA backend
#   libudev-dev                 - udev headers for serial-port discovery tools
#   libfontconfig1-dev, fonts-dejavu-core - plotters' text rendering in PNG plots
#   alsa-utils                  - arecord/aplay, used to check a microphone by hand
#   openssl                     - scripts/make-link-certs, the link's lab certificates
#   iproute2                    - `ip netns`, the two hosts of the link's system test
set -euo pipefail

packages=(pkg-config libasound2-dev libudev-dev libfontconfig1-dev fonts-dejavu-core alsa-utils openssl iproute2)
missing=()
for p in "${packages[@]}"; do
    if ! dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed"; then
        missing+=("$p")
    fi
done

if ((${#missing[@]})); then
    echo "installing system packages: ${missing[*]}"
    sudo_cmd=()
    if [[ $(id -u) -ne 0 ]]; then sudo_cmd=(sudo); fi
    "${sudo_cmd[@]}" apt-get update -qq
    DEBIAN_FRONTEND=noninteractive "${sudo_cmd[@]}" apt-get install -y -qq --no-install-recommends "${missing[@]}"
fi

if ! command -v cargo >/dev/null 2>&1; then
    echo "error: cargo (Rust 1.95 or newer) is not on PATH; install Rust with rustup first" >&2
    exit 1
fi
