#!/bin/sh
# Installs Debian's chromium and chromium-driver for the report's browser test
# (tests/test_compare.py) where apt-get is usable; elsewhere it says so, and
# that one test is skipped with the reason.  Called by `make setup`.
command -v chromium >/dev/null 2>&1 && command -v chromedriver >/dev/null 2>&1 && exit 0
if command -v apt-get >/dev/null 2>&1 && [ "$(id -u)" = 0 ]; then
    export DEBIAN_FRONTEND=noninteractive
    apt-get install -y --no-install-recommends chromium chromium-driver >/dev/null 2>&1 ||
        { apt-get update >/dev/null 2>&1 &&
          apt-get install -y --no-install-recommends chromium chromium-driver >/dev/null 2>&1; } ||
        echo "note: apt-get could not install chromium; the report's browser test will be skipped"
else
    echo "note: chromium is not installed (needs apt-get as root); the report's browser test will be skipped"
fi
exit 0
