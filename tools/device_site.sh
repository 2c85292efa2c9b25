# usage: . tools/device_site.sh        (sourced, from the repo root, by the tools/*.sh and
#                                       benchmarks/gpu_*.sh scripts)
#
# For a GPU host that has no package index: the wheels of lazyrl's dependencies are carried in
# .whl/ in the repo root (see tools/README.md). On a host with a GPU (nvidia-smi) and a .whl/
# folder, installs them once into .site/ (pip --no-index --target) and puts .site/ and src/ on
# PYTHONPATH. Elsewhere (no nvidia-smi or no .whl/) it changes nothing.
if [ -d .whl ] && command -v nvidia-smi >/dev/null; then
  [ -d .site/brax ] || python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir \
    --upgrade --target .site .whl/*.whl 2>&1 | tail -2
  export PYTHONPATH=$PWD/.site:$PWD/src${PYTHONPATH:+:$PYTHONPATH}
fi
