# Sourced by the scripts: make (if missing) and activate the virtual environment $COOPAC_VENV (.venv),
# then install coopac with the extras in $1, at the versions of constraints.txt (those of the committed evidence).
cd "$(dirname "${BASH_SOURCE[0]}")/.."
VENV="${COOPAC_VENV:-.venv}"
if [ ! -x "$VENV/bin/python" ]; then
  python3 -m venv "$VENV"
fi
"$VENV/bin/python" -m pip install -q --upgrade pip
"$VENV/bin/python" -m pip install -q -c constraints.txt -e ".[$1]"
