# Sourced by the bench scripts: creates bench/.venv with the pinned peers once, sets $PY.
venv="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)/.venv"
if [ ! -x "$venv/bin/python" ] || ! "$venv/bin/python" -c "import gtsam, numpy" 2>/dev/null; then
  python3 -m venv "$venv"
  "$venv/bin/pip" install --quiet --upgrade pip
  "$venv/bin/pip" install --quiet "gtsam==4.3.0" numpy || "$venv/bin/pip" install --quiet gtsam numpy
fi
PY="$venv/bin/python"
