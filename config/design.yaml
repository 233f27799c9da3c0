# hexpipe study configuration. Validated against workflow/schemas/design.schema.yaml.
# Values marked (adopted) fill gaps in the thesis: see docs/decisions.md.

preset: demo              # smoke | demo | thesis (override: snakemake --config preset=thesis)
base_seed: 1234           # every random stream is derived from this (docs/decisions.md, "Seeds")
threads: 1                # torch threads per training cell (hexpipe train --threads overrides)
common_starts: true       # (adopted) replicant r of every set trains on the same start offsets (decisions.md)
tilt_scale: 1.0           # gain on the body-tilt quaternion's x, y, z (C), saturated at ±1; 1 = raw (SPEC)

reward:                   # thesis eq. 12, SPEC §4: r = k (C1 vx - C2 tilt^2 - C3 |dy| - C4 |h - h_ref|) + C5 Ts/T_f
  form: thesis            # thesis ([48]'s form, k = Ts / reference_dt) | ts_weighted (k = Ts: hexpipe before behaviour 2)
  weights: [50, 5, 50, 50, 1000]   # C1..C5 (Table 7)
  reference_dt: 0.025     # Ts (s) at which k = 1: the thesis's; an episode's total then does not depend on Ts
  h_ref: null             # m, height of the body's underside; null = the nominal gait's mean (0.1113)
  horizon: null           # T_f (s) of the constant term; null = the episode length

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

analysis:
  trim_worst: 3           # replicants dropped per run ("best 7" of 10)
  trim_min_keep: 2        # ...but never fewer than this many kept (small presets keep replication)
  transform: exp          # exp | none
  scale: search           # number, or "search" (maximise R^2 of the full model)
  scale_bounds: [100.0, 1000000.0]   # log-grid search range for s
  alpha: 0.05             # backward-elimination significance level
  confidence: 0.90        # interval level for the predictions
  top_k: 3                # validation sets
  bootstrap_reps: 2000    # stratified bootstrap for the IQM intervals
  iqm_confidence: 0.95    # level of the IQM bootstrap intervals (rliable's default)

ddpg:                     # SPEC §5; identical for every preset
  rates: reference48      # reference48 (actor 1e-4, critic 1e-3) | thesis_text (swapped)
  gamma: 0.99
  tau: 0.005              # (adopted) SPEC's 1e-3 saturated the actor at small budgets (docs/demo-results.md)
  buffer_size: 1000000
  ou_theta: 1.0           # (adopted) 1/s: noise correlation time 1 s ([48]: 0.15, i.e. 6.7 s = a whole episode)
  ou_sigma: 0.25          # (adopted) stationary std sigma/sqrt(2 theta) = 0.18, as [48]'s 0.1/sqrt(0.3)
  ou_dt: null             # OU time step (s); null = the control sample time Ts (MATLAB's noise uses the agent's Ts)
  grad_clip: 1.0          # per parameter tensor, L2 norm (MATLAB's GradientThresholdMethod "l2norm")
  actor_preact_penalty: 1.0   # (adopted) w * mean(pre-tanh^2) on the actor loss; 0 = plain DDPG
  reward_scale: 0.01      # (adopted) the critic learns Q in units of 0.01 reward (Q ~ 5, not 500); returns unscaled
  critic_only_updates: 0  # gradient steps on the critic alone before the actor starts (measured: no help)
  weight_decay: decoupled # (adopted) AdamW-style L2; coupled (MATLAB's) kills critic units under reward_scale (decisions.md)
  precision: float32      # float32 | bfloat16 (CPU autocast of the update's matmuls; docs/benchmarks.md)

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
