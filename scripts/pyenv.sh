#!/usr/bin/env bash
# The Python environment of the tests: a virtual environment under the target directory
# (target/pyenv, or $CARGO_TARGET_DIR/pyenv) holding the pinned packages of
# scripts/requirements.txt (scikit-learn and what it needs, for tests/tests/data.rs
# and scripts/data_scenarios.py). Nothing is installed outside it.
#
#   scripts/pyenv.sh        # prints the environment's interpreter, creating it if needed
#
# The first run creates the environment and installs the packages (from PyPI, a minute or
# so); it then records the requirements file's hash. Later runs only check that the hash is
# unchanged and that the pinned versions are installed (no network, well under a second). A
# changed requirements file rebuilds the environment.
set -euo pipefail
cd "$(dirname "$0")/.."
requirements=scripts/requirements.txt
target=${CARGO_TARGET_DIR:-target}
case "$target" in
  /*) env_dir="$target/pyenv" ;;
  *) env_dir="$PWD/$target/pyenv" ;;
esac
python="$env_dir/bin/python3"
stamp="$env_dir/requirements.sha256"
want=$(sha256sum "$requirements" | cut -d' ' -f1)

# Every `name==version` of the requirements file is installed in the environment.
pinned_present() {
  "$python" - "$requirements" <<'EOF' 2>/dev/null
import sys
from importlib import metadata
ok = True
for line in open(sys.argv[1]):
    line = line.split("#", 1)[0].strip()
    if not line:
        continue
    name, _, version = line.partition("==")
    try:
        ok &= metadata.version(name) == version
    except metadata.PackageNotFoundError:
        ok = False
sys.exit(0 if ok else 1)
EOF
}

if [ -x "$python" ] && [ "$(cat "$stamp" 2>/dev/null)" = "$want" ] && pinned_present; then
  echo "$python"
  exit 0
fi

if ! command -v python3 >/dev/null 2>&1; then
  echo "scripts/pyenv.sh: python3 not found: the tests need Python 3.11 or newer (for the scikit-learn oracle)" >&2
  exit 1
fi
if ! python3 -c 'import sys; sys.exit(sys.version_info < (3, 11))'; then
  echo "scripts/pyenv.sh: $(python3 --version 2>&1) is too old: the pinned packages of $requirements need Python 3.11 or newer" >&2
  exit 1
fi
if ! python3 -c 'import venv, ensurepip' >/dev/null 2>&1; then
  echo "scripts/pyenv.sh: $(command -v python3) has no venv module (with ensurepip), needed to create $env_dir; on Debian or Ubuntu: apt-get install python3-venv" >&2
  exit 1
fi
echo "scripts/pyenv.sh: creating $env_dir with the packages of $requirements" >&2
rm -rf "$env_dir"
python3 -m venv "$env_dir" >&2
"$python" -m pip install --quiet --disable-pip-version-check -r "$requirements" >&2
if ! pinned_present; then
  echo "scripts/pyenv.sh: $env_dir lacks a package of $requirements after the install" >&2
  exit 1
fi
echo "$want" >"$stamp"
echo "$python"
