# hexpipe study configuration. Validated against workflow/schemas/design.schema.yaml.
# Values marked (adopted) fill gaps in the thesis: see docs/decisions.md.

preset: demo              # smoke | demo | thesis (override: snakemake --config preset=thesis)
base_seed: 1234           # every random stream is derived from this (docs/decisions.md, "Seeds")
threads: 1                # torch threads per training cell (hexpipe train --threads overrides)
# The training keys this file does not name -- tilt_scale, common_starts, reward: and ddpg: -- take their
# defaults from hexpipe/rl/hyperparameters.py, their one source (the adopted values and why: docs/decisions.md;
# every key with its default: docs/config.md). Name here only what you change, for example
#   reward: {weights: [50, 5, 50, 50, 1000], h_ref: 0.11}
#   ddpg: {tau: 0.001, weight_decay: coupled}       # two of [48]'s plain values instead of the adopted ones

scenario: flat            # the thesis's world; --config scenario=rough runs the study in another (issue 17)
scenarios:                # (adopted) conditions of the thesis's future work, §6.2; docs/decisions.md, "Scenarios"
  noisy:                  # datasheet-class sensors of a Fire Ant-size robot (std; IMU bias per sqrt(s))
    sensor_noise:
      joint_angle: 0.0087         # rad: hobby-servo potentiometer, ~0.5 deg
      joint_velocity: 0.05        # rad/s: differentiated position at 40 Hz
      offset: 0.02                # m: localisation of the goal line
      joint_torque: 0.075         # N·m: current-sense estimate, 5 % of the 1.5 N·m limit
      body_linear_velocity: 0.02  # m/s: optical flow
      body_tilt: 0.0175           # rad: MEMS attitude fusion, ~1 deg
      body_angular_velocity: 0.01 # rad/s: MEMS gyro at 40 Hz
      body_height: 0.005          # m: time-of-flight ranger
      contact_force: 0.2          # N: 3-axis foot force sensor
      contact_false_positive: 0.01
      contact_false_negative: 0.02
    bias_drift: {body_linear_velocity: 0.005, body_tilt: 0.002, body_angular_velocity: 0.001}
  heading: {start_heading_range: 0.5}                      # rad: starts up to ~29 deg off the line
  rough: {terrain_rms: 0.01, terrain_correlation: 0.2}     # m: 1 cm bumps, 20 cm apart
  slope: {terrain_slope: 0.05}                              # rad: a 5 % ramp along the line
  damaged: {damaged_leg: LM, damage: frozen}                # the left middle leg locked at its nominal pose
  payload: {payload_mass: 0.3, payload_offset: [0.05, 0.0, 0.02]}   # kg, m: 20 % of the robot's mass

design:
  factors:                # letter -> observation group (SPEC §4)
    A: joint torques
    B: body linear velocities
    C: body tilt
    D: body angular velocities
    E: body height
    F: ground contact (binary)
    G: ground contact forces
  generators: {F: ABCD, G: ABDE}   # Minitab's 2^(7-2), resolution IV; {} = full factorial (128 runs);
                          # "minitab" = Minitab's default generators for `runs` (e.g. 16: E=ABC, F=BCD, G=ACD)
  # runs: 32              # optional; required with generators: minitab, checked against explicit ones
  model_order: 3          # highest interaction order considered for model terms

costs:                    # (adopted) what each observation group's sensors cost (issue 18; docs/decisions.md)
  unit: USD               # order-of-magnitude part prices for a Fire Ant-size hexapod (18 hobby servos, ~2 kg)
  groups:
    A: 900                # 18 joint torque sensors, miniature strain-gauge class, ~$50 each
    B: 40                 # body linear velocity: an optical-flow + range module (IMU integration drifts)
    C: 25                 # body tilt: a 9-axis IMU with on-chip attitude fusion
    D: 10                 # body angular velocity: a 3-axis MEMS gyro
    E: 15                 # body height: a time-of-flight range sensor
    F: 12                 # ground contact: 6 micro switches, ~$2 each
    G: 900                # ground contact forces: 6 three-axis force sensors, ~$150 each
  margin: 1000            # (adopted) reward per episode a set may lie below the best and still be "as good"
                          # (issue 26; ~6 % of the 16 500 between the nominal gait and walking on the line)
  mcb_draws: 10000        # Monte-Carlo draws of the simultaneous (MCB) critical values, seeded from base_seed

analysis:
  trim_worst: 3           # replicants dropped per run ("best 7" of 10)
  trim_min_keep: 2        # ...but never fewer than this many kept (small presets keep replication)
  transform: exp          # exp | none
  scale: search           # number, "search" (maximise R^2 of the full model; thesis), or "profile" (max. profile likelihood with the Jacobian, Box-Cox style)
  scale_bounds: [100.0, 1000000.0]   # log-grid search range for s
  alpha: 0.05             # backward-elimination significance level
  confidence: 0.90        # interval level for the predictions
  top_k: 3                # validation sets
  bootstrap_reps: 2000    # stratified bootstrap for the IQM intervals
  iqm_confidence: 0.95    # level of the IQM bootstrap intervals (rliable's default)
  budgets: auto           # anytime analysis (hexpipe budgets): episode counts to re-analyse the study at, from its
                          # curves; auto = multiples of the preset's window up to its episodes (demo 20, 40, 60)
  pi_reference: main_effects  # run-mean PI's variance of a run mean: from the main-effects model's residual
                          # (never eliminated, so not shrunk by the selection; conservative when real
                          # interactions exist) or "reduced" (the final model's own; exact for a fixed model)
  selection: worst_case    # (adopted, issue 26) hexpipe's intervals after elimination count each kept interaction's
                          # variance κ = E[T² | |T| ≥ c] times (5.6 at α 0.05): none = as if the model were fixed

validation:               # SPEC §7 step 7 (issue 25): how the predicted top sets are tested; docs/decisions.md, "Validation"
  mode: fresh             # fresh: new replicants of every top set from the validation seed stream (R/validation/);
                          # reuse: the thesis's protocol, a top set that is a design run is scored from its design cells
  replicants: auto        # per top set: an integer (a multiple of the preset's replicants), or auto = the fewest
                          # blocks of the preset's replicants whose shortfall test has `power` against `shortfall`
  shortfall: 2000.0       # (adopted) reward units below the prediction the validation must detect
  power: 0.8              # ...with this probability (at every top set's prediction)
  alpha: 0.05             # one-sided level of the shortfall test ("the set's mean is below its prediction")
  max_replicants: 9       # cap on auto (per top set): 3 blocks in the demo, 27 validation cells at most (study time)

calibration:              # `hexpipe calibrate` in the workflow (issue 26): synthetic studies at this design and replication
  studies: 100            # per scenario (Monte-Carlo SE of a 5 % level about 0.5 %); each costs one `analyze`
  bootstrap_reps: 200     # IQM bootstrap resamples per synthetic study (fewer than the study's own: speed)
  scenarios: ["null", sparse, lack_of_fit, learn_fail]   # learn_fail resamples the study's own cells

test_paths:               # SPEC §7 item 8
  offsets: [0.0, 0.5, -0.5, 1.0, -1.0, 1.5, -1.5]
  seconds: 30.0
  success_x: 4.0
  success_band: 0.25

presets:                  # budgets (and an optional control_dt): the DDPG algorithm never changes between presets
  smoke:
    replicants: 2
    episodes: 6
    episode_seconds: 2.0
    window: 3
    minibatch: 32
    warmup_steps: 64
    update_every: 1
    checkpoint_every: 2
    test_seconds: 5.0     # test paths shortened: smoke checks the plumbing, not the science
    validation: {replicants: 2}   # one block of fresh replicants: plumbing, not power
    calibration: {studies: 10}    # a few synthetic studies: plumbing, not levels (demo/thesis: calibration.studies)
  demo:                   # the default (issue 14): 32 runs x 3 replicants x 60 episodes; trimming drops 1 per run
    replicants: 3
    episodes: 60          # body tilt and all-observation sets learn by 40-60 episodes (docs/demo-results.md)
    episode_seconds: 15.0
    control_dt: 0.1       # the agent acts every 0.1 s (thesis: 0.025): 4x fewer updates per simulated second
    window: 20
    minibatch: 64
    warmup_steps: 1000
    update_every: 1
    checkpoint_every: 10
  thesis:
    replicants: 10
    episodes: 1000
    episode_seconds: 15.0
    window: 250
    minibatch: 250
    warmup_steps: 250
    update_every: 1
    checkpoint_every: 25
    validation: {mode: reuse}     # the thesis's protocol (SPEC §7.7): its run 31 = solution 3 scored from the design cells
    keep_end_state: false # (adopted) no <cell>.end/ (~0.7 GB a cell, 1e6-transition buffer); true lets episodes grow
