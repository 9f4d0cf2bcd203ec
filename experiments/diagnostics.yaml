# Not in the paper: which half of each pixel decision the trained model gets right
# (policy=half_oracle, g2p/policies.py; docs/cpu_instrument.md section 15). The benchmark
# decides episodes by the region decisions (turns, stops); these rows take them from the GT
# oracle with the model's forward pixel, or the reverse, or the oracle's turns and pixels with
# the model's STOP (gt_turns); the clock row takes every turn and
# pixel from the oracle and stops after a fixed number of actions chosen on train (what
# reading progress as a step count gives; docs/cpu_instrument.md section 19). Not part of
# experiments=[all]; run it
# by name: python -m experiments experiments=[diagnostics] scale=cpu
artefact: "Diagnostics (not in the paper): the pixel decision's halves, model against GT"
report: table
default: false
table:
  name: diagnostics
  title: "Which half of the pixel decision the trained model gets right (diagnostic, not in the paper)"
  source: "none: docs/cpu_instrument.md section 15"
  first_column: Method
  columns: [r2r.success, r2r.spl, r2r.ne, r2r.calls, rxr.success, rxr.spl, rxr.ne, rxr.calls]
rows:
  goal2pixel: {label: "Goal2Pixel (its own regions and pixels)", overrides: [policy=vlm]}
  gt_regions: {label: "GT regions, the model's forward pixel (half_oracle oracle=region)",
               overrides: [policy=half_oracle, policy.params.oracle=region, policy.params.digits=mean]}
  gt_pixels: {label: "the model's regions, the GT forward pixel (half_oracle oracle=pixel)",
              overrides: [policy=half_oracle, policy.params.oracle=pixel]}
  gt_turns: {label: "GT turns and pixels, the model's STOP (half_oracle oracle=stop)",
             overrides: [policy=half_oracle, policy.params.oracle=stop]}
  clock: {label: "GT turns and pixels, STOP by a blind clock chosen on train (clock_oracle)",
          overrides: [policy=clock_oracle]}
