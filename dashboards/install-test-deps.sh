#!/usr/bin/env bash
# Installs what dashboards/tests need on a fresh Debian machine: headless Chromium and its
# driver (Debian packages), and this package with its test extras (pip). Idempotent: quick
# when everything is already there.
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
PYTHON="${PYTHON:-python3}"

if ! command -v chromium >/dev/null 2>&1 || ! command -v chromedriver >/dev/null 2>&1; then
    echo "install-test-deps: installing chromium and chromium-driver (apt)"
    SUDO=""
    if [ "$(id -u)" != 0 ]; then SUDO="sudo"; fi
    $SUDO apt-get update -qq
    DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends \
        chromium chromium-driver >/dev/null
fi

# pip is quick when the installed versions already satisfy the requirements; reinstall the
# package itself only when its sources are newer than the last install.
stamp="$here/.install-stamp"
if [ ! -f "$stamp" ] || [ -n "$(find "$here/pyproject.toml" "$here/src" -newer "$stamp" -print -quit)" ] \
    || ! "$PYTHON" -c "import prehend_client, prehend_dash, selenium, PIL, pytest, zenoh, rerun" 2>/dev/null; then
    echo "install-test-deps: pip install $here[test]"
    "$PYTHON" -m pip install --quiet --disable-pip-version-check --root-user-action=ignore "$here[test]"
    touch "$stamp"
fi
echo "install-test-deps: $(chromium --version 2>/dev/null | head -1); $("$PYTHON" -c 'from importlib.metadata import version as v; print("eclipse-zenoh", v("eclipse-zenoh"), "dash", v("dash"))')"
