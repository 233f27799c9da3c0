$schema: "https://json-schema.org/draft/2020-12/schema"
description: hexpipe study configuration (config/design.yaml)
type: object
additionalProperties: false
required: [preset, base_seed, design, analysis, ddpg, test_paths, presets]
properties:
  preset: {type: string}
  base_seed: {type: integer, minimum: 0}
  threads: {type: integer, minimum: 1}
  common_starts: {type: boolean}
  tilt_scale: {type: number, exclusiveMinimum: 0}
  reward:
    description: the reward of thesis eq. 12 (SPEC §4); every key changes what a cell trains
    type: object
    additionalProperties: false
    properties:
      form: {enum: [thesis, ts_weighted], description: "thesis: [48]'s form, k = Ts / reference_dt; ts_weighted: k = Ts (hexpipe before behaviour version 2)"}
      weights: {type: array, items: {type: number, minimum: 0}, minItems: 5, maxItems: 5, description: "C1..C5 (Table 7)"}
      reference_dt: {type: number, exclusiveMinimum: 0, description: "Ts (s) at which k = 1 in the thesis form"}
      h_ref: {oneOf: [{type: number, exclusiveMinimum: 0}, {type: 'null'}], description: "reference underside height (m); null = the nominal gait's mean"}
      horizon: {oneOf: [{type: number, exclusiveMinimum: 0}, {type: 'null'}], description: "T_f of the constant term (s); null = the episode length"}
  design:
    type: object
    additionalProperties: false
    required: [factors, generators]
    properties:
      factors:
        type: object
        minProperties: 2
        propertyNames: {pattern: "^[A-Z]$"}
        additionalProperties: {type: string}
      generators:
        oneOf:
          - type: object
            propertyNames: {pattern: "^[A-Z]$"}
            additionalProperties: {type: string, pattern: "^[A-Z]+$"}
          - const: minitab
      runs: {type: integer, minimum: 2}
      model_order: {type: integer, minimum: 1, maximum: 7}
  analysis:
    type: object
    additionalProperties: false
    properties:
      trim_worst: {type: integer, minimum: 0}
      trim_min_keep: {type: integer, minimum: 1}
      transform: {enum: [exp, none]}
      scale: {oneOf: [{type: number, exclusiveMinimum: 0}, {const: search}]}
      scale_bounds: {type: array, items: {type: number, exclusiveMinimum: 0}, minItems: 2, maxItems: 2}
      alpha: {type: number, exclusiveMinimum: 0, exclusiveMaximum: 1}
      confidence: {type: number, exclusiveMinimum: 0, exclusiveMaximum: 1}
      top_k: {type: integer, minimum: 1}
      bootstrap_reps: {type: integer, minimum: 10}
      iqm_confidence: {type: number, exclusiveMinimum: 0, exclusiveMaximum: 1}
  ddpg:
    type: object
    additionalProperties: false
    properties:
      rates: {enum: [reference48, thesis_text]}
      gamma: {type: number, minimum: 0, maximum: 1}
      tau: {type: number, exclusiveMinimum: 0, maximum: 1}
      buffer_size: {type: integer, minimum: 1}
      ou_theta: {type: number, minimum: 0}
      ou_sigma: {type: number, minimum: 0}
      ou_dt: {oneOf: [{type: number, exclusiveMinimum: 0}, {type: 'null'}]}
      grad_clip: {type: number, exclusiveMinimum: 0}
      actor_preact_penalty: {type: number, minimum: 0}
      reward_scale: {type: number, exclusiveMinimum: 0}
      critic_only_updates: {type: integer, minimum: 0}
      weight_decay: {enum: [coupled, decoupled]}
      precision: {enum: [float32, bfloat16]}
  test_paths:
    type: object
    additionalProperties: false
    properties:
      offsets: {type: array, items: {type: number}, minItems: 1}
      seconds: {type: number, exclusiveMinimum: 0}
      success_x: {type: number}
      success_band: {type: number, exclusiveMinimum: 0}
  presets:
    type: object
    minProperties: 1
    additionalProperties:
      type: object
      additionalProperties: false
      required: [replicants, episodes, episode_seconds, window, minibatch, warmup_steps, update_every, checkpoint_every]
      properties:
        replicants: {type: integer, minimum: 1}
        episodes: {type: integer, minimum: 1}
        episode_seconds: {type: number, exclusiveMinimum: 0}
        window: {type: integer, minimum: 1}
        minibatch: {type: integer, minimum: 1}
        warmup_steps: {type: integer, minimum: 0}
        update_every: {type: integer, minimum: 1}
        updates_per_step: {type: integer, minimum: 1}
        checkpoint_every: {type: integer, minimum: 1}
        test_seconds: {type: number, exclusiveMinimum: 0}
        control_dt: {type: number, exclusiveMinimum: 0}
