#!/usr/bin/env bash
# Set up demxval on a fresh Debian 12 machine: the engines from Debian's packages, then this
# package with its test and pybullet extras into the python3 on PATH. Safe to run again.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=$(command -v python3)
SUDO=""
[ "$(id -u)" = 0 ] || SUDO="sudo"
need=()
command -v liggghts >/dev/null || need+=(liggghts)
command -v lmp >/dev/null || need+=(lammps)
[ -d /usr/lib/x86_64-linux-gnu/yade-double/py ] || need+=(yade)
command -v strace >/dev/null || need+=(strace)
command -v chromium >/dev/null || need+=(chromium)
echo "setup: engines from Debian's packages (apt-get): liggghts -> /usr/bin/liggghts, lammps -> /usr/bin/lmp,"
echo "setup:   yade -> /usr/lib/x86_64-linux-gnu/yade-double (run under /usr/bin/python3), strace (a test tool),"
echo "setup:   chromium -> /usr/bin/chromium (the browser test opens the report in it, driven by playwright)"
echo "setup: demxval and its Python dependencies (pip, pyproject.toml [test,pybullet]) -> $PY"
echo "setup:   ($("$PY" -c 'import sys; print(sys.prefix)')), editable: this checkout is the package"
# Kratos' wheels pin their own numpy: they get a virtual environment of their own, which the Kratos
# adapter runs (adapters/kratos; $DEMXVAL_KRATOS_PYTHON overrides where it looks)
KRATOS_VENV=/opt/demxval-kratos
KRATOS_PINS=(kratosmultiphysics==10.4.4 kratosdemapplication==10.4.4)
echo "setup: Kratos DEMApplication 10.4.4 (pip, ${KRATOS_PINS[*]}) -> $KRATOS_VENV (its own venv, ~220 MB)"
if "$PY" -c 'import os, sys, sysconfig; sys.exit(not os.path.exists(os.path.join(sysconfig.get_path("stdlib"), "EXTERNALLY-MANAGED")))'; then
  echo "setup: $PY is an interpreter managed by the system's package manager (PEP 668): pip will not" >&2
  echo "setup: install into it. Put another python3 >= 3.11 first on PATH (pyenv, or a virtual environment" >&2
  echo "setup: you activate: python3 -m venv ~/demxval-venv && . ~/demxval-venv/bin/activate) and run this again." >&2
  exit 1
fi
if [ ${#need[@]} -gt 0 ]; then
  echo "setup: installing Debian packages: ${need[*]}"
  $SUDO env DEBIAN_FRONTEND=noninteractive apt-get update -qq
  $SUDO env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${need[@]}" >/dev/null
else
  echo "setup: Debian packages already installed"
fi
KRATOS_CHECK='import importlib.metadata as m, KratosMultiphysics.DEMApplication; assert m.version("KratosDEMApplication") == "10.4.4"'
if "$KRATOS_VENV/bin/python" -c "$KRATOS_CHECK" >/dev/null 2>&1; then
  echo "setup: Kratos already installed"
else
  echo "setup: installing Kratos into $KRATOS_VENV"
  $SUDO "$PY" -m venv "$KRATOS_VENV"
  $SUDO "$KRATOS_VENV/bin/pip" install -q --disable-pip-version-check --root-user-action=ignore "${KRATOS_PINS[@]}"
  "$KRATOS_VENV/bin/python" -c "$KRATOS_CHECK" >/dev/null 2>&1
fi
echo "setup: installing demxval (pip install -e .[test,pybullet])"
# --root-user-action=ignore, on purpose: the README's two commands call `python3` and `demxval`
# from PATH, so the package goes into that interpreter, not a virtual environment the caller's
# shell would not see. On the machines this targets that interpreter is pyenv's own python3
# (not Debian's /usr/bin/python3, which apt and YADE use and pip never touches), so the warning
# pip prints for root ("can break the system package manager") does not apply.
"$PY" -m pip install -q --disable-pip-version-check --root-user-action=ignore -e ".[test,pybullet]"
"$PY" -c "import demxval.cli, demxval.scenarios, pybullet" >/dev/null
echo "setup: done"
