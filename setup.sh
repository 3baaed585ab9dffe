#!/usr/bin/env bash
# Set asdem up on a Debian 12 machine (as root, or with sudo) and run something.
#
#   ./setup.sh demo   install LIGGGHTS + asdem, then run the demo calibration
#   ./setup.sh test   install LIGGGHTS, Slurm, Chromium + asdem[test], then run the tests
#
# asdem goes into a virtual environment at .venv (override with ASDEM_VENV); the Python
# used to make it is $PYTHON (default python3, must be >= 3.11).
set -euo pipefail
cd "$(dirname "$0")"
mode=${1:-demo}
shift || true
venv=${ASDEM_VENV:-.venv}
python=${PYTHON:-python3}

sudo_if_needed() { if [ "$(id -u)" -eq 0 ]; then "$@"; else sudo "$@"; fi; }

apt_packages=(liggghts openmpi-bin python3-venv)
case "$mode" in
  demo) ;;
  test) apt_packages+=(slurmctld slurmd munge chromium) ;;
  *) echo "usage: $0 demo|test [pytest args...]" >&2; exit 2 ;;
esac

missing=()
for p in "${apt_packages[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -gt 0 ]; then
  echo "installing Debian packages: ${missing[*]}"
  sudo_if_needed apt-get update -qq
  sudo_if_needed env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
fi

if [ ! -x "$venv/bin/python" ]; then
  "$python" -m venv "$venv"
fi
"$venv/bin/python" -m pip install -q --upgrade pip
if [ "$mode" = test ]; then
  "$venv/bin/python" -m pip install -q -e '.[test]'
else
  "$venv/bin/python" -m pip install -q -e .
fi
"$venv/bin/asdem" doctor

if [ "$mode" = demo ]; then
  exec "$venv/bin/asdem" calibrate cases/demo-calibration.toml "$@"
fi

# pytest exits 5 when it collected no test: that must not count as a pass
set +e
"$venv/bin/python" -m pytest "$@"
status=$?
set -e
if [ $status -eq 5 ]; then
  echo "pytest collected no tests: failing" >&2
  exit 1
fi
exit $status
