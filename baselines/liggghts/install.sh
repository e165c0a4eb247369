#!/bin/sh
# Installs LIGGGHTS-PUBLIC 3.8.0 (Debian package "liggghts") where apt-get is
# usable; elsewhere it says so, and the liggghts backend reports itself
# unavailable while everything else works.  Called by `make setup`.
command -v liggghts >/dev/null 2>&1 && exit 0
if command -v apt-get >/dev/null 2>&1 && [ "$(id -u)" = 0 ]; then
    export DEBIAN_FRONTEND=noninteractive
    apt-get install -y --no-install-recommends liggghts >/dev/null 2>&1 ||
        { apt-get update >/dev/null 2>&1 && apt-get install -y --no-install-recommends liggghts >/dev/null 2>&1; } ||
        echo "note: apt-get could not install liggghts; the liggghts backend will be unavailable"
else
    echo "note: liggghts is not installed (needs apt-get as root); the liggghts backend will be unavailable"
fi
exit 0
