# The lecture's study (Simani, MEX FDI): Ts = 0.1 s, N = 10000 samples, faults at
# 100/300/500/750 s, 100 Monte-Carlo runs per cell. Values marked "assumed" are engineering
# estimates (MEX's mass properties and thruster layout are not public); sources of the others
# are in docs/spacecraft.md.

seed: 20261214          # root seed: every random number of the study derives from it
ts: 0.1                 # sample time = control cycle, s
n_samples: 10000        # samples per run (1000 s)

spacecraft:
  # Inertia about the centre of mass after the orbit-insertion burn, body frame, kg·m².
  # assumed: 600 kg box bus + propellant tanks + 11 m² wings (docs/spacecraft.md).
  inertia:
    - [830.0, -12.0, 8.0]
    - [-12.0, 300.0, 15.0]
    - [8.0, 15.0, 930.0]
  center_of_mass: [0.0, 0.0, -0.10]   # m, from the bus geometric centre; assumed
  flexible:
    enabled: true
    # Clamped modes of the two wings (wings along ±y). Frequencies and damping from the
    # ~1000 kg class (out-of-plane 0.5 Hz, in-plane 1.2 Hz, torsion 2.5 Hz, ζ = 0.5 %);
    # coupling (kg^0.5·m) from a cantilever estimate (assumed).
    modes:
      - {wing: "+Y", kind: out-of-plane, frequency_hz: 0.5, damping: 0.005, coupling: [0.0, 0.0, 17.0]}
      - {wing: "+Y", kind: in-plane, frequency_hz: 1.2, damping: 0.005, coupling: [8.0, 0.0, 0.0]}
      - {wing: "+Y", kind: torsion, frequency_hz: 2.5, damping: 0.005, coupling: [0.0, 1.5, 0.0]}
      - {wing: "-Y", kind: out-of-plane, frequency_hz: 0.5, damping: 0.005, coupling: [0.0, 0.0, -17.0]}
      - {wing: "-Y", kind: in-plane, frequency_hz: 1.2, damping: 0.005, coupling: [-8.0, 0.0, 0.0]}
      - {wing: "-Y", kind: torsion, frequency_hz: 2.5, damping: 0.005, coupling: [0.0, 1.5, 0.0]}
  thrusters:
    force_n: 10.0               # per thruster (MEX fact sheet: 8 × 10 N)
    min_impulse_bit_ns: 0.04    # assumed (10 N bipropellant class: 0.02–0.05 N·s)
    # Bus corners (bus 1.5 × 1.8 × 1.4 m), canted 35° from the bus x faces (assumed layout);
    # direction is that of the force on the spacecraft.
    units:
      - {position: [0.75, 0.90, -0.70], direction: [-0.819152, 0.0, 0.573576]}
      - {position: [-0.75, 0.90, -0.70], direction: [0.819152, 0.0, 0.573576]}
      - {position: [-0.75, -0.90, -0.70], direction: [-0.819152, 0.0, 0.573576]}
      - {position: [0.75, -0.90, -0.70], direction: [0.819152, 0.0, 0.573576]}
      - {position: [0.75, 0.90, 0.70], direction: [-0.819152, 0.0, -0.573576]}
      - {position: [-0.75, 0.90, 0.70], direction: [0.819152, 0.0, -0.573576]}
      - {position: [-0.75, -0.90, 0.70], direction: [-0.819152, 0.0, -0.573576]}
      - {position: [0.75, -0.90, 0.70], direction: [0.819152, 0.0, -0.573576]}
  engine:
    thrust_n: 414.0             # MEX main engine (JPL MOI page)
    position: [0.0, 0.0, -0.80] # nozzle throat, m; assumed
    direction: [0.0, 0.0, 1.0]  # force on the spacecraft
    tilt_3sigma_deg: 0.2        # assumed (0.25–0.5° usual; calibrated, docs/spacecraft.md)
    offset_3sigma_m: 0.002      # assumed (2–5 mm usual; calibrated)
    # Centre-of-mass migration over the burn (m): the oxidiser tank drains faster than the
    # fuel tank (mixture ratio 1.65), 14 mm in the tanks' plane (facts: 5–15 mm); calibrated.
    com_drift_m: [0.0138, 0.0024, 0.0]
  integrator:
    substeps: 4                 # RK4 steps per control cycle: resolves the 2.5 Hz torsion mode

controller:
  bandwidth_rad_s: [0.8, 2.0, 1.25]  # PD natural frequency per body axis x, y, z (calibrated)
  damping: 0.8
  integral_time_s: 150.0        # PID integral action (the feed-forward takes the burn torque)
  disturbance_feedforward: true # subtract the on-board disturbance estimate
  star_tracker_gain: 0.3        # attitude-estimate correction at each star-tracker update
  rate_gyros: A                 # rate-damping loop reads triad A, B or their mean (A | B | mean)
  estimator_gyros: B            # attitude estimator's propagation (A | B | mean)
  saturation: least_squares     # a demand over the cycle: the closest torque that fits (least_squares | clip | scale)

sensors:
  gyro:
    # Ring-laser gyro of the MEX era (docs/spacecraft.md; L confidence)
    arw_deg_per_sqrt_h: 0.005
    bias_instability_deg_per_h: 0.01
    bias_sigma_deg_per_h: 0.05  # turn-on bias, 1σ, assumed
    scale_factor_ppm: 5.0
    quantisation_arcsec: 1.0
  star_tracker:
    rate_hz: 2.0                # MEX AOCS star-tracker data rate
    cross_boresight_arcsec: 4.0 # 1σ, assumed
    about_boresight_arcsec: 30.0
    bias_arcsec: 7.0            # slow bias, 1σ, assumed
    boresight_axis: 2           # body z
  disturbance_estimate:
    noise_nm: 0.05              # 1σ white, assumed
    bias_walk_nm_per_sqrt_s: 0.002  # random-walk error: unreliable over long times (lecture)

uncertainty:                    # per-run scatter of the campaign plants (identification uses nominal)
  inertia_pct: 3.0              # 1σ on each principal moment
  products_nm2: 5.0             # 1σ on each product of inertia, kg·m²
  thrust_pct: 3.0               # 1σ steady-state thrust scatter
  thruster_misalignment_deg: 0.5  # 1σ pointing error of each thruster
  center_of_mass_m: 0.002       # 1σ per axis (calibrated)

failure:                        # safe-mode triggers (lecture's criteria; docs/spacecraft.md)
  attitude_deg: 2.0             # depointing
  rate_deg_s: 0.04              # body rate in inertial hold (no burn, no commanded slew)
  burn_rate_deg_s: 1.0          # body rate during the burn and commanded slews
  rate_persistence_s: 3.0       # rate above its limit for longer than this
  torque_duty: 0.6              # busiest thruster's demanded on-time fraction (capped at 1) …
  torque_window_s: 50.0         # … averaged over this window, above the duty limit (calibrated)

faults:
  gyro_drift_deg_s_per_s: 0.001 # ramp rate of the Gyro1Drift bias

scenarios:
  # Identification/validation: nominal plant, the burn and a PRBS torque dither so that every
  # thruster fires often; different seeds and dither amplitudes. Tuning: held-out campaign-like
  # runs on scattered plants.
  ident: {runs: 1, plant: nominal, burn: [100.0, 900.0], prbs_torque_nm: 1.0, prbs_hold_s: 0.5, setpoint_deg: 0.5, setpoint_period_s: 20.0}
  valid: {runs: 1, plant: nominal, burn: [50.0, 850.0], prbs_torque_nm: 0.8, prbs_hold_s: 0.7, setpoint_deg: 0.4, setpoint_period_s: 25.0}
  tune: {runs: 4, plant: scattered, burn: [0.0, 700.0], prbs_torque_nm: 0.0, prbs_hold_s: 0.5, setpoint_deg: 0.0, setpoint_period_s: 100.0}
  campaign: {plant: scattered, burn: [0.0, 700.0], prbs_torque_nm: 0.0, prbs_hold_s: 0.5, setpoint_deg: 0.0, setpoint_period_s: 100.0}

ident:
  # Model sets of the order sweep (the lecture's table, workflow/lecture/vaf_order_selection.tsv).
  # method: arx | eiv | n4sid | pem (pem refines the n4sid model of the same order).
  orders: [1, 30]             # sweep range (arx, n4sid)
  pem_orders: [4, 6, 8, 10, 12, 16, 20]   # PEM is costlier: a subset of the range
  eiv_orders: [1, 2, 3, 4, 6, 8]
  block_rows: 20
  select_by: ppcre            # ppcre | vaf, on the validation data
  tolerance_pct: 1.0          # smallest order within this many points of the best
  pem_iterations: 10
  models:
    - {name: ss_cpse_gyro, method: n4sid, inputs: [cpse], outputs: [gyro], exclude: [cpse.mode, cpse.delay]}
    - {name: ss_thruster_gyro, method: n4sid, inputs: [thruster], outputs: [gyro]}
    - {name: pem_thruster_gyro, method: pem, inputs: [thruster], outputs: [gyro]}
    - {name: arx_thruster_gyro, method: arx, inputs: [thruster], outputs: [gyro]}
    - {name: arx_cpse_gyro, method: arx, inputs: [cpse], outputs: [gyro], exclude: [cpse.mode, cpse.delay]}
    - {name: eiv_thruster_gyro, method: eiv, inputs: [thruster], outputs: [gyro]}
    - {name: arx_thruster_quaternion, method: arx, inputs: [thruster], outputs: [quaternion]}
    # Beyond the lecture's sets: the torque the flight computer expects from its pulses and
    # the disturbance estimate as inputs carry the impulse itself (a binary valve flag does
    # not: it is on in every burn cycle of the thrusters that oppose the engine torque).
    - {name: ss_torque_gyro, method: n4sid, inputs: [torque, disturbance], outputs: [gyro], exclude: [torque.demand_x, torque.demand_y, torque.demand_z]}

design:
  # One detector per fault family (the lecture's thruster and gyro tables).
  weighting: identity         # identity | whiten (W of r = W(y − C x̂))
  burn_in_s: 20.0             # observer transient ignored at the start of every run
  th: 0.1                     # band of the simulated signature (the lecture's empirical th)
  onset_s: 300.0              # fault time of the simulated faulty tuning runs
  runs: 8                     # faulty tuning runs per fault (seeds of the tune scenario)
  min_fraction: 0.5           # a residual responds if it leaves its band in this share of runs
  window_s: 20.0              # symptom memory (signature) or vote window (voting)
  isolation: signature        # signature | voting
  detectors:
    - {name: thruster, model: ss_torque_gyro, scheme: full, faults: [Thruster2Open, Thruster2Closed, Thruster4Open, Thruster4Closed]}
    # The gyro detector adds hardware redundancy: the weighted mean of the difference of each
    # pair of co-aligned channels (triad A − triad B) beside the model's residuals, and the
    # difference of their stuck-reading indicators (a frozen or dead channel stops moving).
    - {name: gyro, model: arx_thruster_gyro, scheme: dos, outputs: [gyro.g1, gyro.g2, gyro.g3, gyro.g4, gyro.g5, gyro.g6], faults: [Gyro1Null, Gyro1Drift, Gyro1Const],
       redundancy: [[gyro.g1, gyro.g4], [gyro.g2, gyro.g5], [gyro.g3, gyro.g6]], redundancy_windows_s: [2.0, 20.0],
       redundancy_indicators: [frozen, zero]}

tuning:
  # Held-out tuning runs: the tune stream from run first_run on (the tune dataset holds the
  # first ones, which set the bands), every detector fault at every campaign fault time.
  first_run: 100
  runs: 10                    # per faulty cell
  fault_free_runs: 100        # fault-free plants: the thresholds of the matched test come from them
  validation_runs: 10         # second held-out set, stream "tune-validation"
  false_alarm_target: 0.0
  # The fault tests' thresholds (matched, fault_cusum) scaled so that a fault-free run of a
  # new plant alarms with probability <= alpha: split-conformal over calibration_runs
  # fault-free plants of their own seed stream (needs calibration_runs >= 1/alpha - 1).
  false_alarm: {alpha: 0.001, calibration_runs: 1000}
  persistence: 1              # samples outside the band before an alarm
  sigma_grid: [1.0, 6.0, 0.1] # start, stop, step
  th_grid: [0.0, 1.0, 0.05]
  cusum: {arl_samples: 100000, k: 0.5}   # two-sided CUSUM per component, h from the ARL
  chi2: {arl_samples: 100000, symptom_sigma: 1.0}  # χ² of the whitened residual vector
  adaptive: {th: 0.1, window_s: 10.0}    # band widening with input activity
  # Signature-matched test per fault: weighted mean over window_s, thresholds margin × the
  # fault-free envelope by flight mode and time in it, fault directions averaged over the
  # first symptom_s after each onset, the decision taken over isolation_s after the first
  # alarm and then latched. A stuck valve shows in the first second (the closed loop then
  # hides it); a gyro ramp needs seconds to be told from a frozen reading, and the gyro's
  # decision bounds each component to ±clip σ (a loop diverging after a gyro fault drives
  # the triad difference far beyond the components that tell the faults apart).
  matched: {window_s: 1.0, margin: 1.25, symptom_s: 1.0, isolation_s: 1.0,
            detectors: {gyro: {symptom_s: 10.0, isolation_s: 10.0, clip: 3.0}}}
  # Actuator-fault CUSUM (detectors of thruster faults): each fault's residual signature
  # predicted from the commanded on-times, the log-likelihood ratio of the full fault on
  # residuals whitened by flight mode and time in it (bins ending at bins_s), a per-run bias
  # removed over bias_window_s; thresholds margin × the fault-free envelope by mode and time in
  # it (timing tolerance lag_s), never below ln(arl_samples); decision over isolation_s.
  fault_cusum: {bias_window_s: 8.0, bins_s: [5.0, 10.0, 20.0, 40.0, 80.0, 160.0], margin: 1.25,
                arl_samples: 100000, lag_s: 1.0, isolation_s: 1.0}
  fixed:                      # further settings the campaign evaluates (the lecture's)
    thruster: {sigma: [3.0, 2.316], th: [0.1, 0.254]}
    gyro: {sigma: [3.0, 2.237], th: [0.1, 0.3]}

campaign:
  faults: [Thruster2Open, Thruster2Closed, Thruster4Open, Thruster4Closed, Gyro1Null, Gyro1Drift, Gyro1Const]
  fault_times: [100.0, 300.0, 500.0, 750.0]
  runs: 100                   # per fault case and fault time
  fault_free_runs: 2000       # the fault-free cell: no alarm in 2000 bounds the rate by 0.18 %
  shard_size: 100             # runs per shard (an outcome file): one cell per shard here
  shards_per_job: 15          # shards per Snakemake job: few, fat jobs on a small machine
                              # (two here: a job's shards share its start-up and each batch's
                              # draws and fault-free runs); config/cluster.yaml (the SLURM
                              # profile) makes both small
  batch_runs: 25              # runs simulated and judged at once: a job's memory (~7 MB a
                              # run) whatever the shard; no result depends on it

tables:
  # The lecture's tables 21–28 and 21a–24a (and the headline tables beside them) need the
  # detectors thruster and gyro and the lecture's values in tuning.fixed; false leaves them out.
  lecture: true
