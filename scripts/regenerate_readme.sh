#!/usr/bin/env bash
# Regenerates every result the README quotes, into reports/ (and the README's figures into
# docs/img/). Each line is the command printed beside its table in the README.
# Usage: bash scripts/regenerate_readme.sh [STEP ...]   (no STEP: all of them, in order)
set -euo pipefail
cd "$(dirname "$0")/.."
R=${REHABTWIN:-.venv/bin/rehabtwin}
export MUJOCO_GL=${MUJOCO_GL:-egl}
step() { [ $# -eq 0 ] || [[ " $STEPS " == *" $1 "* ]]; }
STEPS=" ${*:-all} "
[ "$STEPS" = " all " ] && STEPS=" main compare deferred readings validate stability patient faults sweep paper figures "
if step main; then
  $R ellipse --out reports/ellipse --payload 1.5
  for c in pdc-rules pid pdc-article; do $R ellipse --out reports/ellipse_$c --payload 1.5 --controller $c || true; done
  cp reports/ellipse/tracking.png docs/img/main_job_tracking.png
fi
step compare && $R compare --out reports/compare
step deferred && $R deferred --out reports/deferred
step readings && $R readings --out reports/readings
step validate && $R tune validate --out reports/validate --belief both
step stability && $R tune stability --out reports/stability
step patient && $R patient --out reports/patient
step faults && $R faults --out reports/faults
step sweep && $R sweep --grid payload.mass=0,0.5,1,1.5,2,3,5 --controller pid --controller pdc --out reports/sweep --no-progress
step paper && $R paper --out reports/paper --no-progress
step figures && .venv/bin/python -m experiments.doc_figures --out docs/img
echo "regenerated: $STEPS"
