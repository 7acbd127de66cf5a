$schema: "https://json-schema.org/draft/2020-12/schema"
description: >
  mexfdi study configuration. Units are in the key names or comments of config/config.yaml.
type: object
additionalProperties: false
required: [seed, ts, n_samples, spacecraft, controller, sensors, uncertainty, failure, faults, scenarios, ident, design, tuning, campaign]
definitions:
  vec3:
    type: array
    items: {type: number}
    minItems: 3
    maxItems: 3
  nonneg: {type: number, minimum: 0}
  grid:
    type: array
    items: {type: number, minimum: 0}
    minItems: 3
    maxItems: 3
  positive: {type: number, exclusiveMinimum: 0}
  scenario:
    type: object
    additionalProperties: false
    required: [plant, burn, prbs_torque_nm, prbs_hold_s, setpoint_deg, setpoint_period_s]
    properties:
      runs: {type: integer, minimum: 1}
      plant: {enum: [nominal, scattered]}
      burn:
        type: array
        items: {type: number, minimum: 0}
        minItems: 2
        maxItems: 2
      prbs_torque_nm: {$ref: "#/definitions/nonneg"}
      prbs_hold_s: {$ref: "#/definitions/positive"}
      setpoint_deg: {type: number, minimum: 0, maximum: 180, description: "half-range of the set-point manoeuvres per axis, deg"}
      setpoint_period_s: {$ref: "#/definitions/positive"}
properties:
  seed: {type: integer, minimum: 0, description: root seed of every random number}
  ts: {$ref: "#/definitions/positive", description: "sample time and control cycle, s; the sampled attitude loop (controller.bandwidth_rad_s, controller.damping) must be stable at it, and ts / spacecraft.integrator.substeps must keep RK4 stable on the fastest flexible mode"}
  n_samples: {type: integer, minimum: 10, description: samples per run}
  spacecraft:
    type: object
    additionalProperties: false
    required: [inertia, center_of_mass, flexible, thrusters, engine, integrator]
    properties:
      inertia:
        type: array
        minItems: 3
        maxItems: 3
        items: {$ref: "#/definitions/vec3"}
      center_of_mass: {$ref: "#/definitions/vec3"}
      flexible:
        type: object
        additionalProperties: false
        required: [enabled, modes]
        properties:
          enabled: {type: boolean}
          modes:
            type: array
            items:
              type: object
              additionalProperties: false
              required: [frequency_hz, damping, coupling]
              properties:
                wing: {type: string}
                kind: {type: string}
                frequency_hz: {$ref: "#/definitions/positive"}
                damping: {type: number, minimum: 0, exclusiveMaximum: 1}
                coupling: {$ref: "#/definitions/vec3"}
      thrusters:
        type: object
        additionalProperties: false
        required: [force_n, min_impulse_bit_ns, units]
        properties:
          force_n: {$ref: "#/definitions/positive"}
          min_impulse_bit_ns: {$ref: "#/definitions/nonneg"}
          units:
            type: array
            minItems: 8
            maxItems: 8
            items:
              type: object
              additionalProperties: false
              required: [position, direction]
              properties:
                position: {$ref: "#/definitions/vec3"}
                direction: {$ref: "#/definitions/vec3"}
      engine:
        type: object
        additionalProperties: false
        required: [thrust_n, position, direction, tilt_3sigma_deg, offset_3sigma_m, com_drift_m]
        properties:
          thrust_n: {$ref: "#/definitions/nonneg"}
          position: {$ref: "#/definitions/vec3"}
          direction: {$ref: "#/definitions/vec3"}
          tilt_3sigma_deg: {type: number, minimum: 0, maximum: 180}
          offset_3sigma_m: {$ref: "#/definitions/nonneg"}
          com_drift_m: {$ref: "#/definitions/vec3"}
      integrator:
        type: object
        additionalProperties: false
        required: [substeps]
        properties:
          substeps: {type: integer, minimum: 1, maximum: 100}
  controller:
    type: object
    additionalProperties: false
    required: [bandwidth_rad_s, damping, integral_time_s, disturbance_feedforward, star_tracker_gain, rate_gyros, estimator_gyros, saturation]
    properties:
      bandwidth_rad_s:
        type: array
        items: {$ref: "#/definitions/positive"}
        minItems: 3
        maxItems: 3
      damping: {$ref: "#/definitions/positive"}
      integral_time_s: {$ref: "#/definitions/positive"}
      disturbance_feedforward: {type: boolean}
      star_tracker_gain: {type: number, minimum: 0, maximum: 1}
      rate_gyros: {enum: [A, mean, B]}
      estimator_gyros: {enum: [A, mean, B]}
      saturation: {enum: [scale, clip, least_squares]}
  sensors:
    type: object
    additionalProperties: false
    required: [gyro, star_tracker, disturbance_estimate]
    properties:
      gyro:
        type: object
        additionalProperties: false
        required: [arw_deg_per_sqrt_h, bias_instability_deg_per_h, bias_sigma_deg_per_h, scale_factor_ppm, quantisation_arcsec]
        properties:
          arw_deg_per_sqrt_h: {$ref: "#/definitions/nonneg"}
          bias_instability_deg_per_h: {$ref: "#/definitions/nonneg"}
          bias_sigma_deg_per_h: {$ref: "#/definitions/nonneg"}
          scale_factor_ppm: {$ref: "#/definitions/nonneg"}
          quantisation_arcsec: {$ref: "#/definitions/nonneg"}
      star_tracker:
        type: object
        additionalProperties: false
        required: [rate_hz, cross_boresight_arcsec, about_boresight_arcsec, bias_arcsec, boresight_axis]
        properties:
          rate_hz: {$ref: "#/definitions/positive"}
          cross_boresight_arcsec: {$ref: "#/definitions/nonneg"}
          about_boresight_arcsec: {$ref: "#/definitions/nonneg"}
          bias_arcsec: {$ref: "#/definitions/nonneg"}
          boresight_axis: {enum: [0, 1, 2]}
      disturbance_estimate:
        type: object
        additionalProperties: false
        required: [noise_nm, bias_walk_nm_per_sqrt_s]
        properties:
          noise_nm: {$ref: "#/definitions/nonneg"}
          bias_walk_nm_per_sqrt_s: {$ref: "#/definitions/nonneg"}
  uncertainty:
    type: object
    additionalProperties: false
    required: [inertia_pct, products_nm2, thrust_pct, thruster_misalignment_deg, center_of_mass_m]
    properties:
      inertia_pct: {type: number, minimum: 0, maximum: 30}
      products_nm2: {$ref: "#/definitions/nonneg"}
      thrust_pct: {type: number, minimum: 0, maximum: 30}
      thruster_misalignment_deg: {type: number, minimum: 0, maximum: 180}
      center_of_mass_m: {$ref: "#/definitions/nonneg"}
  failure:
    type: object
    additionalProperties: false
    required: [attitude_deg, rate_deg_s, burn_rate_deg_s, rate_persistence_s, torque_duty, torque_window_s]
    properties:
      attitude_deg: {type: number, exclusiveMinimum: 0, maximum: 180, description: "depointing limit, deg"}
      rate_deg_s: {$ref: "#/definitions/positive"}
      burn_rate_deg_s: {$ref: "#/definitions/positive"}
      rate_persistence_s: {$ref: "#/definitions/nonneg"}
      torque_duty: {type: number, exclusiveMinimum: 0, maximum: 1}
      torque_window_s: {$ref: "#/definitions/positive"}
  faults:
    type: object
    additionalProperties: false
    required: [gyro_drift_deg_s_per_s]
    properties:
      gyro_drift_deg_s_per_s: {type: number}
  scenarios:
    type: object
    required: [ident, valid, tune, campaign]
    additionalProperties: {$ref: "#/definitions/scenario"}
  ident:
    type: object
    additionalProperties: false
    required: [orders, pem_orders, eiv_orders, block_rows, select_by, tolerance_pct, pem_iterations, models]
    properties:
      orders:
        type: array
        items: {type: integer, minimum: 1, maximum: 200}
        minItems: 2
        maxItems: 2
      pem_orders: {type: array, items: {type: integer, minimum: 1, maximum: 200}, minItems: 1}
      eiv_orders: {type: array, items: {type: integer, minimum: 1, maximum: 200}, minItems: 1}
      block_rows: {type: integer, minimum: 2, maximum: 200}
      select_by: {enum: [ppcre, vaf]}
      tolerance_pct: {type: number, minimum: 0, maximum: 100}
      pem_iterations: {type: integer, minimum: 0}
      models:
        type: array
        minItems: 1
        items:
          type: object
          additionalProperties: false
          required: [name, method, inputs, outputs]
          properties:
            name: {type: string, pattern: "^[A-Za-z0-9_-]+$", maxLength: 64, description: "model set name; it becomes file names (results/models/<name>.npz): letters, digits, _ and -, at most 64 characters"}
            method: {enum: [arx, eiv, n4sid, pem]}
            inputs: {type: array, items: {type: string}, minItems: 1}
            outputs: {type: array, items: {type: string}, minItems: 1}
            exclude: {type: array, items: {type: string}}
  design:
    type: object
    additionalProperties: false
    required: [weighting, burn_in_s, th, onset_s, runs, min_fraction, window_s, isolation, detectors]
    properties:
      weighting: {enum: [identity, whiten]}
      burn_in_s: {$ref: "#/definitions/nonneg"}
      th: {$ref: "#/definitions/nonneg"}
      onset_s: {$ref: "#/definitions/nonneg"}
      runs: {type: integer, minimum: 1}
      min_fraction: {type: number, exclusiveMinimum: 0, maximum: 1}
      window_s: {$ref: "#/definitions/positive", description: "symptom memory or vote window, s; from one sample (ts) to the run (n_samples × ts)"}
      isolation: {enum: [signature, voting]}
      detectors:
        type: array
        minItems: 1
        items:
          type: object
          additionalProperties: false
          required: [name, model, scheme, faults]
          properties:
            name: {type: string, pattern: "^[A-Za-z0-9_-]+$", maxLength: 64, description: "detector name; it becomes file names (results/design/<name>.json, results/tables/<name>_*): letters, digits, _ and -, at most 64 characters. The lecture's tables need detectors named thruster and gyro unless tables.lecture is false"}
            model: {type: string}
            scheme: {enum: [full, dos, gos]}
            outputs: {type: array, items: {type: string}, minItems: 1, uniqueItems: true, description: "telemetry columns or groups; a full bank takes exactly its model's outputs (omit the key), a gos bank needs two or more"}
            faults: {type: array, items: {type: string}, minItems: 1, uniqueItems: true}
            redundancy:
              type: array
              items: {type: array, items: {type: string}, minItems: 2, maxItems: 2}
            redundancy_windows_s:
              type: array
              items: {$ref: "#/definitions/positive"}
              minItems: 1
              uniqueItems: true
            redundancy_indicators:
              description: >-
                Stuck-reading indicators (frozen: the reading repeats; zero: it reads 0) whose
                difference over each redundancy pair is a residual too (mexfdi.indicators).
              type: array
              items: {enum: [frozen, zero]}
              uniqueItems: true
  tuning:
    type: object
    additionalProperties: false
    required: [first_run, runs, fault_free_runs, validation_runs, false_alarm_target, false_alarm, persistence, sigma_grid, th_grid, cusum, chi2, adaptive, matched, fault_cusum, fixed]
    properties:
      first_run: {type: integer, minimum: 0}
      runs: {type: integer, minimum: 1}
      fault_free_runs: {type: integer, minimum: 1}
      validation_runs: {type: integer, minimum: 1}
      false_alarm_target: {type: number, minimum: 0, maximum: 1}
      false_alarm:
        type: object
        additionalProperties: false
        required: [alpha, calibration_runs]
        description: "the fault tests' thresholds set for a per-run false alarm <= alpha (split-conformal); calibration_runs >= 1/alpha - 1"
        properties:
          alpha: {type: number, exclusiveMinimum: 0, maximum: 0.5}
          calibration_runs: {type: integer, minimum: 1, maximum: 1000000}
      persistence: {type: integer, minimum: 1}
      sigma_grid: {$ref: "#/definitions/grid", description: "[start, stop, step], stop included: start ≤ stop, step ≥ 1e-6, at most 10000 points"}
      th_grid: {$ref: "#/definitions/grid", description: "[start, stop, step], stop included: start ≤ stop, step ≥ 1e-6, at most 10000 points"}
      cusum:
        type: object
        additionalProperties: false
        required: [arl_samples, k]
        properties:
          arl_samples: {type: number, exclusiveMinimum: 2}
          k: {$ref: "#/definitions/positive"}
      chi2:
        type: object
        additionalProperties: false
        required: [arl_samples, symptom_sigma]
        properties:
          arl_samples: {type: number, exclusiveMinimum: 1}
          symptom_sigma: {$ref: "#/definitions/nonneg"}
      adaptive:
        type: object
        additionalProperties: false
        required: [th, window_s]
        properties:
          th: {$ref: "#/definitions/nonneg"}
          window_s: {$ref: "#/definitions/positive", description: "input-activity window, s; from one sample (ts) to the run"}
      matched:
        type: object
        additionalProperties: false
        required: [window_s, margin, symptom_s, isolation_s]
        description: "window_s, symptom_s and isolation_s (here and per detector) from one sample (ts) to the run (n_samples × ts)"
        properties:
          window_s: {$ref: "#/definitions/positive"}
          margin: {type: number, minimum: 1}
          symptom_s: {$ref: "#/definitions/positive"}
          isolation_s: {$ref: "#/definitions/positive"}
          clip:
            description: >-
              Bound (in σ) on each whitened residual component in the isolation decision;
              absent: none (mexfdi.matched.Matched.test).
            $ref: "#/definitions/positive"
          detectors:
            type: object
            additionalProperties:
              type: object
              additionalProperties: false
              properties:
                window_s: {$ref: "#/definitions/positive"}
                margin: {type: number, minimum: 1}
                clip: {$ref: "#/definitions/positive"}
                symptom_s: {$ref: "#/definitions/positive"}
                isolation_s: {$ref: "#/definitions/positive"}
      fault_cusum:
        type: object
        additionalProperties: false
        required: [bias_window_s, bins_s, margin, arl_samples, lag_s, isolation_s]
        description: >-
          The actuator-fault CUSUM of a detector of thruster faults (mexfdi.fault_cusum):
          bias_window_s and isolation_s from one sample (ts) to the run, lag_s at most the run;
          bins_s the ends of the whitening bins in time in flight mode, ascending from one
          sample, at least one sample apart.
        properties:
          bias_window_s: {$ref: "#/definitions/positive", description: "time constant of the per-run bias removal, s"}
          bins_s:
            type: array
            minItems: 1
            items: {$ref: "#/definitions/positive"}
            description: "ends of the whitening bins in time in flight mode, s (the last bin runs to the end of the mode)"
          margin: {type: number, minimum: 1, description: "thresholds are margin × the fault-free envelope"}
          arl_samples: {type: number, exclusiveMinimum: 1, description: "thresholds at least ln(arl_samples)"}
          lag_s: {$ref: "#/definitions/nonneg", description: "timing tolerance of the threshold schedule, s"}
          isolation_s: {$ref: "#/definitions/positive", description: "decision window after the first alarm, s"}
      fixed:
        type: object
        description: "further σ and th settings per detector (a name of design.detectors); while tables.lecture is true it must hold the lecture's values (thruster σ 3, 2.316 and th 0.1, 0.254; gyro σ 3, 2.237 and th 0.1, 0.3)"
        additionalProperties:
          type: object
          additionalProperties: false
          properties:
            sigma: {type: array, items: {type: number, exclusiveMinimum: 0}}
            th: {type: array, items: {type: number, minimum: 0}}
  tables:
    type: object
    additionalProperties: false
    description: tables the tables stage writes (optional section)
    properties:
      lecture:
        type: boolean
        description: >
          the lecture's tables 21-28 and 21a-24a, and the headline tables beside them
          (default true). While true, the config must have detectors named thruster and gyro and
          the lecture's sigma and th values in tuning.fixed; false leaves those tables out and
          lifts those rules.
  replication:
    type: object
    additionalProperties: false
    description: >
      the whole study again at other root seeds, the target replication (optional section;
      without it, 3 replicas judged on 2000 unseen plants)
    properties:
      seeds:
        type: integer
        minimum: 0
        description: "replicas, each at a root seed drawn from seed (stream replication-seeds; default 3)"
      unseen_runs:
        type: integer
        minimum: 1
        description: >
          fault-free plants of a stream no replica draws (replication-unseen) that every
          replica's headline detectors are judged on (default 2000)
  robustness:
    type: object
    additionalProperties: false
    description: >
      the headline detectors as tuned, on the campaign's runs with the plant's uncertainty
      scaled, the target robustness (optional section; defaults in mexfdi.config.robustness)
    properties:
      scales:
        type: array
        minItems: 1
        uniqueItems: true
        items: {type: number, exclusiveMinimum: 0}
        description: "multipliers of the plant's scatter, sensor noise and modal coupling (default 1, 1.5, 2)"
      runs: {type: integer, minimum: 1, description: "campaign runs per fault case and fault time (default 100)"}
      fault_free_runs: {type: integer, minimum: 1, description: "fault-free campaign runs (default 500)"}
      fault_times:
        type: array
        minItems: 1
        uniqueItems: true
        items: {type: number, minimum: 0}
        description: "s, each one of campaign.fault_times (default its second)"
  campaign:
    type: object
    additionalProperties: false
    required: [faults, fault_times, runs, fault_free_runs, shard_size, shards_per_job, batch_runs]
    properties:
      shard_size: {type: integer, minimum: 1}
      shards_per_job: {type: integer, minimum: 1}
      batch_runs: {type: integer, minimum: 1}
      faults:
        type: array
        minItems: 1
        uniqueItems: true
        items: {type: string}
        description: "every one in some detector's faults, and every detector with one of them"
      fault_times:
        type: array
        minItems: 1
        uniqueItems: true
        items: {type: number, minimum: 0}
        description: "s, inside the horizon; distinct in six significant digits (the shard ids) and on distinct samples"
      runs: {type: integer, minimum: 1}
      fault_free_runs: {type: integer, minimum: 1, description: "the fault-free cell's runs, at least runs (its first runs are the faulty cells' plants)"}
  datasets:
    type: object
    additionalProperties: false
    description: >
      where the identification, validation and tuning telemetry come from (optional section;
      without it the study simulates them). docs/telemetry.md gives the files' layout and units.
    required: [source]
    properties:
      source:
        enum: [simulate, files]
        description: "simulate: the config's scenarios; files: the user's files of datasets.files"
      files:
        type: object
        additionalProperties: false
        description: "a path or glob per dataset (relative to the working directory), each a .parquet or .mcap file of docs/telemetry.md's layout; needed for source files"
        properties:
          ident: {type: string, minLength: 1}
          valid: {type: string, minLength: 1}
          tune: {type: string, minLength: 1}
      columns:
        type: object
        description: "our column (a catalogue column, docs/telemetry.md) -> the files' name for it, in our units"
        additionalProperties: {type: string, minLength: 1}
  detect:
    type: object
    additionalProperties: false
    description: >
      the logs the detect target judges with the study's detectors (optional section; not part
      of the study: the workflow keeps it out of results/config.json)
    properties:
      telemetry:
        description: "a path or glob, or a list of them, of .parquet or .mcap logs (docs/telemetry.md)"
        anyOf:
          - {type: string, minLength: 1}
          - {type: array, minItems: 1, items: {type: string, minLength: 1}}
      columns:
        type: object
        description: "our column -> the logs' name for it (as datasets.columns)"
        additionalProperties: {type: string, minLength: 1}
      fail_on_alarm:
        description: "the detect jobs fail (exit status 1) when anything alarmed (default false)"
        anyOf: [{type: boolean}, {enum: ["true", "false", "True", "False"]}]
