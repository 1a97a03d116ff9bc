# Sourced by scripts/demo and scripts/test: creates (or reuses) the project's
# virtual environment in .venv and exports the environment every process that
# may start ROS 2 needs. Self-contained: a fresh clone needs only Python and pip.
#
#   AG_PYTHON   interpreter to build the venv with (default: Python 3.12, ROS 2
#               Jazzy's own, through pyenv when present; else python3)
#   AG_VENV     venv folder (default: <repo>/.venv)

AG_ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
AG_VENV="${AG_VENV:-$AG_ROOT/.venv}"

_ag_pick_python() {
    if [ -n "${AG_PYTHON:-}" ]; then echo "$AG_PYTHON"; return; fi
    if PYENV_VERSION=3.12.1 python3.12 -c 'import sys' >/dev/null 2>&1; then
        echo "env PYENV_VERSION=3.12.1 python3.12"; return
    fi
    if command -v python3.12 >/dev/null 2>&1 && python3.12 -c 'import sys' >/dev/null 2>&1; then
        echo "python3.12"; return
    fi
    echo "python3"
}

# Reinstall when the dependency declaration changes.
_ag_stamp="$(cat "$AG_ROOT/setup.py" "$AG_ROOT/package.xml" | sha256sum | cut -c1-16)"
if [ ! -x "$AG_VENV/bin/python" ] || [ "$(cat "$AG_VENV/.ag_stamp" 2>/dev/null)" != "$_ag_stamp" ]; then
    py="$(_ag_pick_python)"
    echo "[actionground] creating $AG_VENV with $($py --version 2>&1) (log: $AG_VENV.install.log)" >&2
    $py -m venv "$AG_VENV"
    if ! { "$AG_VENV/bin/python" -m pip install --upgrade pip \
           && "$AG_VENV/bin/python" -m pip install -e "$AG_ROOT[all,test]"; } > "$AG_VENV.install.log" 2>&1; then
        tail -n 40 "$AG_VENV.install.log" >&2
        echo "[actionground] installing the environment failed; full log: $AG_VENV.install.log" >&2
        exit 1
    fi
    echo "$_ag_stamp" > "$AG_VENV/.ag_stamp"
    echo "[actionground] environment ready" >&2
fi
export PATH="$AG_VENV/bin:$PATH"
AG_PY="$AG_VENV/bin/python"

# DDS stays on this machine unless the user opens it up (docs/nodes.md, "DDS").
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
export RMW_IMPLEMENTATION="${RMW_IMPLEMENTATION:-rmw_fastrtps_cpp}"

# Offscreen rendering of the sim's cameras (MUJOCO_GL=egl, Mesa's llvmpipe on the CPU): Mesa's
# EGL from Debian when it is missing and apt can be used (root); otherwise the camera tests skip
# and say what to install (docs/nodes.md, "mujoco_bridge").
if ! ldconfig -p 2>/dev/null | grep -q "libEGL_mesa.so"; then
    if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
        echo "[actionground] installing Mesa EGL for offscreen rendering (log: $AG_VENV.apt.log)" >&2
        { apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq \
              libegl1 libegl-mesa0 libgl1-mesa-dri libgbm1; } > "$AG_VENV.apt.log" 2>&1 \
            || echo "[actionground] Mesa EGL not installed (see $AG_VENV.apt.log): no camera images" >&2
    fi
fi
