#!/usr/bin/env bash
# Idempotent set-up: Debian packages for headless rendering and the browser tests (chromium),
# then .venv with moc and its extras.
set -euo pipefail
cd "$(dirname "$0")/.."

# chromium: tests/server/test_browser.py drives Debian's build through Playwright, so no
# browser is ever downloaded.
DEB_PACKAGES=(libegl1 libegl-mesa0 libgl1-mesa-dri libosmesa6 libglib2.0-0 chromium)
PYTHON=${PYTHON:-python3}
VENV=.venv
EXTRAS=${MOC_EXTRAS:-sim,server,dev}

missing=()
if command -v dpkg-query >/dev/null 2>&1; then
  for pkg in "${DEB_PACKAGES[@]}"; do
    if ! dpkg-query -W -f='${Status}' "$pkg" 2>/dev/null | grep -q "install ok installed"; then
      missing+=("$pkg")
    fi
  done
else
  echo "setup: not a Debian-like system; make sure EGL or OSMesa (Mesa) libraries are installed" >&2
fi
if [ ${#missing[@]} -gt 0 ]; then
  if [ "$(id -u)" -eq 0 ]; then
    echo "setup: installing Debian packages: ${missing[*]}"
    export DEBIAN_FRONTEND=noninteractive
    apt-get update -qq
    apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
  else
    echo "setup: missing Debian packages: ${missing[*]}" >&2
    echo "setup: not root, so I cannot install them; run: sudo apt-get install ${missing[*]}" >&2
    exit 1
  fi
fi

# PostgreSQL: the server's PostgreSQL tests use the machine's cluster (they fail under
# CI=true when it is unreachable). Start installed clusters that are down.
if command -v pg_lsclusters >/dev/null 2>&1; then
  while read -r version cluster _port status _rest; do
    if [ "$status" = "down" ]; then
      if [ "$(id -u)" -eq 0 ]; then
        echo "setup: starting PostgreSQL $version/$cluster"
        pg_ctlcluster --skip-systemctl-redirect "$version" "$cluster" start ||
          echo "setup: could not start PostgreSQL $version/$cluster" >&2
      else
        echo "setup: PostgreSQL $version/$cluster is down; start it: sudo pg_ctlcluster $version $cluster start" >&2
      fi
    fi
  done < <(pg_lsclusters --no-header 2>/dev/null)
else
  echo "setup: PostgreSQL is not installed: the PostgreSQL tests skip (and fail under CI=true);" \
    "install the postgresql package or point MOC_TEST_POSTGRES_URL at a server" >&2
fi

if ! "$PYTHON" -c 'import sys; sys.exit(0 if sys.version_info >= (3, 11) else 1)' 2>/dev/null; then
  echo "setup: moc needs Python >= 3.11 as '$PYTHON' (set PYTHON=/path/to/python3.11)" >&2
  exit 1
fi
if [ ! -x "$VENV/bin/python" ]; then
  "$PYTHON" -m venv "$VENV" || {
    echo "setup: '$PYTHON -m venv' failed; on Debian install python3-venv" >&2
    exit 1
  }
fi

# Reinstall only when the project's declared dependencies changed.
stamp="$VENV/.moc-installed-$(cat pyproject.toml | sha256sum | cut -c1-16)-$EXTRAS"
if [ ! -f "$stamp" ]; then
  "$VENV/bin/python" -m pip install -q --upgrade pip
  "$VENV/bin/python" -m pip install -q -e ".[$EXTRAS]"
  rm -f "$VENV"/.moc-installed-*
  touch "$stamp"
fi
