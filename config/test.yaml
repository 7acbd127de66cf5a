# Tiny study for tests and CI: merged over config/config.yaml (snakemake --configfile).
n_samples: 1500
scenarios:
  ident: {runs: 1, plant: nominal, burn: [20.0, 130.0], prbs_torque_nm: 1.0, prbs_hold_s: 0.5, setpoint_deg: 0.5, setpoint_period_s: 20.0}
  valid: {runs: 1, plant: nominal, burn: [10.0, 120.0], prbs_torque_nm: 0.8, prbs_hold_s: 0.7, setpoint_deg: 0.4, setpoint_period_s: 25.0}
  tune: {runs: 2, plant: scattered, burn: [0.0, 100.0], prbs_torque_nm: 0.0, prbs_hold_s: 0.5, setpoint_deg: 0.0, setpoint_period_s: 100.0}
  campaign: {plant: scattered, burn: [0.0, 100.0], prbs_torque_nm: 0.0, prbs_hold_s: 0.5, setpoint_deg: 0.0, setpoint_period_s: 100.0}
campaign:
  faults: [Thruster2Open, Gyro1Null]
  fault_times: [50.0, 100.0]
  runs: 2
  fault_free_runs: 3
  shard_size: 1
ident:
  orders: [1, 8]
  pem_orders: [4]
  eiv_orders: [2]
  block_rows: 10
  pem_iterations: 3
design:
  onset_s: 60.0
  runs: 2
  burn_in_s: 10.0
tuning:
  runs: 2
  fault_free_runs: 2
  validation_runs: 2
  false_alarm: {alpha: 0.05, calibration_runs: 19}
  sigma_grid: [2.0, 4.0, 1.0]
  th_grid: [0.0, 0.4, 0.2]
replication: {seeds: 2, unseen_runs: 4}
robustness: {runs: 2, fault_free_runs: 3}
