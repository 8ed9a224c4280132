#!/usr/bin/env bash
# The figures of docs/results.md, from the stores of the runs/results_*.toml runs.
#   bash runs/results_figures.sh [DIR_WITH_STORES] [OUT_DIR]     (defaults: . docs/results)
# Task ids: in results_anisotropy.h5 cell 0 is delta = 0.001 and cell 6 delta = 0.15; in
# results_drive_maps.h5 cells 0, 1, 2 are f_ext = 1e-3, 1e-2, 1e-1 (config order).
set -euo pipefail
D=${1:-.}
O=${2:-docs/results}
PY=${PYTHON:-python}
mkdir -p "$O"
plot() { "$PY" -m pyflow.plot "$@" --dpi 90; }

# 1. yield drag
plot flow-fraction "$D/results_yield_drag.h5" "$D/results_drag_curve.h5" --pool -o "$O/flow_fraction.png"
plot flow-fraction "$D/results_yield_drag.h5" "$D/results_seed_code.h5" --select phi=1.0,1.2 \
    --labels "paper's model,seed-code scene" -o "$O/flow_fraction_seed_code.png"
plot drag "$D/results_yield_drag.h5" "$D/results_drag_curve.h5" --pool -o "$O/drag.png"
plot drag-velocity "$D/results_yield_drag.h5" "$D/results_drag_curve.h5" --pool \
    --select phi=1.0,1.2 -o "$O/drag_velocity.png"
plot energy "$D/results_yield_drag.h5" --task c0016_r0000 -o "$O/energy_arrested.png"
plot energy "$D/results_yield_drag.h5" --task c0018_r0000 -o "$O/energy_flowing.png"

# 2. anisotropy
plot anisotropy "$D/results_anisotropy.h5" --lags 100 300 1200 -o "$O/abar.png"
plot anisotropy "$D/results_seed_anisotropy.h5" --lags 100 300 1200 \
    --title "seed-code scene" -o "$O/abar_seed_code.png"

# 3. maps (the paper's lag 900 for the two polydispersities)
for c in 0 6; do
  t=c000${c}_r0000
  plot displacement "$D/results_anisotropy.h5" --task $t --lag 900 --scale 2 -o "$O/disp_$t.png"
  plot d2min "$D/results_anisotropy.h5" --task $t --lag 900 -o "$O/d2min_$t.png"
  plot neighbor-change "$D/results_anisotropy.h5" --task $t --lag 900 -o "$O/nc_$t.png"
  plot nonaffine "$D/results_anisotropy.h5" --task $t --lag 900 -o "$O/na_$t.png"
done
plot displacement "$D/results_drive_maps.h5" --task c0000_r0000 --lag 300 --scale 2 -o "$O/drive_1e-3.png"
plot displacement "$D/results_drive_maps.h5" --task c0001_r0000 --lag 300 --scale 0.25 -o "$O/drive_1e-2.png"
plot displacement "$D/results_drive_maps.h5" --task c0002_r0000 --lag 50 --scale 0.125 -o "$O/drive_1e-1.png"

# 5. bubble-bubble friction (b = 0 from the section 1 stores; results_friction_anisotropy.h5:
# cells c0004..c0007 are delta = 0.15 with b / zeta = 0, 0.1, 1, 10)
plot flow-fraction "$D/results_yield_drag.h5" "$D/results_drag_curve.h5" "$D/results_friction.h5" \
    "$D/results_friction_drag_curve.h5" --pool --select phi=1.2 -o "$O/friction_flow_fraction.png"
plot drag-velocity "$D/results_yield_drag.h5" "$D/results_drag_curve.h5" "$D/results_friction.h5" \
    "$D/results_friction_drag_curve.h5" --pool --select phi=1.2 -o "$O/friction_drag_velocity.png"
plot anisotropy "$D/results_friction_anisotropy.h5" --lags 100 1200 -o "$O/friction_abar.png"
for c in 4 6 7; do
  t=c000${c}_r0000
  plot displacement "$D/results_friction_anisotropy.h5" --task $t --lag 900 --scale 2 -o "$O/friction_disp_$t.png"
  plot d2min "$D/results_friction_anisotropy.h5" --task $t --lag 900 -o "$O/friction_d2min_$t.png"
done

# 6. yield drag against obstacle size (L_y = 20) and channel width (sigma_obs = 10), and
# 7. against phi (the stores of runs/search_*.toml)
"$PY" -m pyflow.studies.yield_drag_scaling "$D/search_obstacle_size.h5" --along sigma_obs \
    --figure "$O/yield_drag_sigma_obs.png" > /dev/null
"$PY" -m pyflow.studies.yield_drag_scaling "$D/search_channel_width.h5" \
    "$D/search_obstacle_size.h5" --select sigma_obs=10 --along L_y \
    --figure "$O/yield_drag_width.png" > /dev/null
"$PY" -m pyflow.studies.yield_drag_scaling "$D/search_jamming.h5" "$D/search_yield_drag.h5" \
    --along phi --figure "$O/yield_drag_phi.png" > /dev/null
