#!/usr/bin/env bash
# Regenerates every result the README quotes, into reports/ (the full outputs: CSV, JSON,
# figures), and copies into the repository only what the README and docs/ show: the campaign
# tables as Markdown (docs/fault_campaign*/faults.md, docs/patient_campaign.md) and the images
# they display, each into its one fixed name under docs/img/ (replaced in place: no new files).
# Each line is the command printed beside its table in the README.
# Usage: bash scripts/regenerate_readme.sh [STEP ...]   (no STEP: all of them, in order)
set -euo pipefail
cd "$(dirname "$0")/.."
R=${REHABTWIN:-.venv/bin/rehabtwin}
export MUJOCO_GL=${MUJOCO_GL:-egl}
step() { [ $# -eq 0 ] || [[ " $STEPS " == *" $1 "* ]]; }
STEPS=" ${*:-all} "
[ "$STEPS" = " all " ] && STEPS=" article_twin readings fair main compare deferred tune table3 validate stability stretch patient faults faults_patient supervision sweep paper figures gif viewer mc export fuzzy verdict "
# the article twin first: every number on the article-matched twin (deferred, readings, tune's
# RMS_SIMU, compare's article rows) is on the preset it writes
# tracked files are written under reports/ and copied over (the output guard keeps a fresh
# checkout's tracked files: rehabtwin writes only where it wrote before)
step article_twin && $R identify calibrate --from-article --out reports/article_twin --preset-out reports/article_twin_preset/article.json \
  && cp reports/article_twin_preset/article.json twin/presets/article.json
# the reading study next: pdc-article's default (a step below runs it) follows its best reading
step readings && $R readings --out reports/readings
# the shipped gains (controllers/data/tuned_*.json), re-tuned on the coupled twins of today's article
# preset (about 60 min of both cores); every step after it runs the gains it ships
step fair && $R tune coupled --Ts 0.025 --iterations 14 --agents 10 --seeds 2025 2026 --designs pdc pdc-rules pid --out reports/fair --ship --workers 2 --threads 1
if step main; then
  $R ellipse --out reports/ellipse --payload 1.5
  for c in pdc-rules pid pdc-article; do $R ellipse --out reports/ellipse_$c --payload 1.5 --controller $c || true; done
  cp reports/ellipse/tracking.png docs/img/main_job_tracking.png
fi
if step compare; then
  $R compare --out reports/compare
  $R compare --payload 1.5 --controller pid --controller pdc --controller pdc-rules --controller pdc-article --out reports/compare_1.5kg
  .venv/bin/python -m experiments.command_parts --out reports/told_parts.md
fi
if step deferred; then
  $R deferred --out reports/deferred
  cp reports/deferred/deferred_levels_pdc-article.png docs/img/deferred_levels_pdc_article.png
  cp reports/deferred/deferred_coupling.png docs/img/deferred_coupling.png
fi
step tune && $R tune campaign --Ts 0.025 --twin article --out reports/tune
step table3 && $R identify table3 --out reports/identify_table3   # Table 3 on the bench twin, 10 000 epochs
step validate && $R tune validate --out reports/validate --belief both
step stability && $R tune stability --out reports/stability
if step stretch; then
  $R patient-stretch --grade all --out reports/stretch-all
  cp reports/stretch-all/stretch.png docs/img/ashworth_calibration.png
fi
if step patient; then
  $R patient --out reports/patient
  { echo "# A patient at the handle (generated: \`rehabtwin patient --out DIR\`, defaults; copied here from DIR/patient.md)"; echo; tail -n +2 reports/patient/patient.md; } > docs/patient_campaign.md
  cp reports/patient/tradeoff.png docs/img/patient_tradeoff.png
fi
if step faults; then
  $R faults --out reports/faults
  mkdir -p docs/fault_campaign && cp reports/faults/faults.md docs/fault_campaign/
  cp reports/faults/faults.png docs/img/faults.png
  # the former default: one channel, driver off for every trip (the README's comparison)
  $R faults --out reports/faults_one_channel_driver_off --reaction category --own-encoder 0 --runaway-persist 0.015
fi
if step faults_patient; then
  # the single-instant matrix (pid), the default supervisor: its own encoder, a one-instant
  # runaway check, cause-aware reactions
  $R faults --out reports/faults_patient --controller pid --n 1 --patients relaxed spastic rigid weak assist resist tremor --set physics.timestep=0.00025
  mkdir -p docs/fault_campaign_patient && cp reports/faults_patient/faults.md docs/fault_campaign_patient/
  cp reports/faults_patient/faults.png docs/img/faults_patient.png
  # the full product (the issue's must-show) and its hazard table (docs/hazards.md, under its header)
  $R faults --out reports/faults_patient_full --controller pdc --controller pid --n 4 --patients relaxed spastic rigid weak assist resist tremor --set physics.timestep=0.00025
  mkdir -p docs/fault_campaign_patient_full && cp reports/faults_patient_full/faults.md docs/fault_campaign_patient_full/
  .venv/bin/python -m experiments.hazards reports/faults_patient_full > reports/hazards_table.md
  # the same with one stop for every trip (driver off), and with one channel (the supervisor
  # reading the controller's encoder, pwm_runaway over 15 ms: docs/hazards_one_channel.md)
  $R faults --out reports/faults_patient_full_driver_off --controller pdc --controller pid --n 4 --patients relaxed spastic rigid weak assist resist tremor --set physics.timestep=0.00025 --reaction category
  mkdir -p docs/fault_campaign_patient_full_driver_off && cp reports/faults_patient_full_driver_off/faults.md docs/fault_campaign_patient_full_driver_off/
  $R faults --out reports/faults_patient_full_one_channel --controller pdc --controller pid --n 4 --patients relaxed spastic rigid weak assist resist tremor --set physics.timestep=0.00025 --own-encoder 0 --runaway-persist 0.015
  mkdir -p docs/fault_campaign_patient_full_one_channel && cp reports/faults_patient_full_one_channel/faults.md docs/fault_campaign_patient_full_one_channel/
  .venv/bin/python -m experiments.hazards reports/faults_patient_full_one_channel > reports/hazards_one_channel.md
  # each channel alone (the README's numbers only)
  $R faults --out reports/faults_patient_full_15ms --controller pdc --controller pid --n 4 --patients relaxed spastic rigid weak assist resist tremor --set physics.timestep=0.00025 --runaway-persist 0.015
  $R faults --out reports/faults_patient_full_no_own --controller pdc --controller pid --n 4 --patients relaxed spastic rigid weak assist resist tremor --set physics.timestep=0.00025 --own-encoder 0
fi
if step supervision; then
  .venv/bin/python -m experiments.false_alarms --duration 7 --seeds 3 > reports/false_alarms.md
  # one channel, one stop for every trip (docs/faults.md section 2)
  .venv/bin/python -m experiments.false_alarms --duration 7 --seeds 3 --supervisor '{"own_encoder_counts": 0, "runaway_persist": null, "reaction": "category"}' > reports/false_alarms_one_channel.md
  # a frozen controller encoder caught with / without the supervisor's own encoder
  $R faults --out reports/frozen_16384 --fault encoder_frozen --controller pdc --controller pid --n 8
  $R faults --out reports/frozen_0 --fault encoder_frozen --controller pdc --controller pid --n 8 --own-encoder 0
  # the README's table is pid, one instant per kind (the full product: --controller pdc --controller pid --n 4)
  .venv/bin/python -m experiments.stop_strategies --controller pid --n 1 --patients relaxed spastic rigid weak assist resist tremor --set physics.timestep=0.00025 --out reports/stop_strategies > reports/stop_strategies.md
fi
step sweep && $R sweep --grid payload.mass=0,0.5,1,1.5,2,3,5 --controller pid --controller pdc --out reports/sweep --fresh --no-progress
step paper && $R paper --out reports/paper --no-progress
step figures && .venv/bin/python -m experiments.doc_figures --out reports/figures  # shown nowhere: not copied
if step gif; then
  $R ellipse --out reports/ellipse_pdc
  $R render reports/ellipse_pdc --ghost-decoupled bench --out reports/ellipse_pdc.gif \
    --width 360 --height 270 --fps 8 --speed 1.5 --start 6.3 --azimuth -60 --elevation -50 --no-reflection
  cp reports/ellipse_pdc.gif docs/img/ellipse_pdc.gif
fi
if step viewer; then
  $R ellipse --patient spastic --out reports/ellipse_spastic
  $R view reports/ellipse_spastic --screenshot reports/viewer.png --shot-after 4 && cp reports/viewer.png docs/img/viewer.png
fi
if step mc; then
  $R sweep --preset robustness --out reports/robustness --new --fresh --no-progress   # 10 000 draws, about 30 min
  cp reports/robustness/figures/mc_coupled.png docs/img/mc_robustness.png
fi
if step export; then  # the C export: host cost, and the cycles on the targets (make toolchains)
  .venv/bin/python benchmarks/bench_export.py --no-pil --repeats 10 > reports/bench_export_host.txt
  .venv/bin/python benchmarks/bench_export.py --pil-only > reports/bench_export_pil.txt   # about 5 min
  .venv/bin/python benchmarks/bench_export.py --supervisor-only > reports/bench_export_supervisor.txt
fi
if step fuzzy; then  # i26, README "A fuzzy controller designed on this robot": TS models, pdc-lmi, self-calibration, effort
  for j in q1 q12; do $R identify ts-model --joint $j --out reports/ts_model_$j --ship; done
  $R tune coupled --iterations 14 --agents 10 --seeds 2025 2026 --designs pdc-lmi --out reports/fair_lmi --ship --workers 2 --threads 1
  $R identify startup --out reports/startup --mc 50
  .venv/bin/python -m experiments.effort_table --out reports/effort.md
  $R tune validate --out reports/validate_lmi --belief all
fi
if step verdict; then  # i26 item 4, README "The fair verdict": 5 GWO seeds per design (no --ship), MC, bootstrap (about 2 CPU-hours)
  $R tune coupled --Ts 0.025 --iterations 14 --agents 10 --seeds 2025 2026 2027 2028 2029 --designs pdc pdc-rules pid --out reports/fair5 --workers 2 --threads 1 --quiet
  $R tune verdict --runs reports/fair5 reports/fair_lmi --out reports/verdict --mc 1000 --workers 2
  # tuned not told (README "Tuned the way it will run"), the warm-started per-rule search, pdc-lmi
  T="--Ts 0.025 --iterations 14 --agents 10 --belief nominal --workers 2 --threads 1 --quiet"
  $R tune coupled $T --seeds 2025 2026 2027 2028 2029 --designs pdc pid --out reports/fair5_nt
  $R tune coupled $T --seeds 2025 2026 2027 2028 2029 --designs pdc-rules --out reports/fair5_nt_rules
  $R tune coupled $T --seeds 2025 2026 2027 2028 2029 --designs pdc-rules-warm --warm-from reports/fair5_nt --out reports/fair5_nt_warm
  $R tune coupled $T --seeds 2025 2026 2027 --designs pdc-lmi --out reports/fair_lmi_nt
  $R tune coupled $T --seeds 2028 2029 --designs pdc-lmi --out reports/fair_lmi_nt2
  $R tune verdict --runs reports/fair5_nt reports/fair5_nt_rules reports/fair5_nt_warm reports/fair_lmi_nt reports/fair_lmi_nt2 --out reports/verdict_nt5 --mc 1000 --beliefs "not told" self-calibrated --reuse reports/verdict_cal --workers 2
  .venv/bin/python -m experiments.effort_table --verdict reports/verdict_nt5 --out reports/effort_nt5.md
  # the tuning set with the box's corners
  $R tune coupled $T --seeds 2025 2026 2027 2028 2029 --designs pid pdc-rules-warm --warm-from reports/fair5_nt --scenarios corners --out reports/fair_corners_nt
  $R tune verdict --runs reports/fair_corners_nt --out reports/verdict_corners --mc 1000 --beliefs "not told" self-calibrated --reuse reports/verdict_cal --workers 2
  $R tune coupled $T --seeds 2025 2026 2027 2028 2029 --designs pid pdc-rules-warm --warm-from reports/fair5_nt --scenarios box --out reports/fair_box_nt
  $R tune verdict --runs reports/fair_box_nt --out reports/verdict_box --mc 1000 --beliefs "not told" self-calibrated --reuse reports/verdict_cal --workers 2
  # why the tail stays (docs/verdict_tail_study.md): each tail draw tuned alone; one gain set on the tail
  for d in pdc-rules pdc pid; do
    .venv/bin/python -m experiments.verdict_oracle --verdict reports/verdict_nt5 --design $d --belief "not told" --top 12 --workers 2 --out reports/oracle_nt5_$d.json
  done
  for d in pdc-rules pid; do
    .venv/bin/python -m experiments.tail_tuning --verdict reports/verdict_nt5 --design $d --belief "not told" --mine 300 --rounds 2 --add 12 --out reports/tail_nt5_$d.json
    .venv/bin/python -m experiments.tail_tuning --verdict reports/verdict_nt5 --design $d --belief "not told" --mine 300 --rounds 1 --add 12 --resume reports/tail_nt5_$d.json --out reports/tail_nt5_${d}_r3.json
  done
  .venv/bin/python -m experiments.effort_table --tail reports/tail_nt5_pid_r3.json reports/tail_nt5_pdc-rules_r3.json
fi
echo "regenerated: $STEPS"
