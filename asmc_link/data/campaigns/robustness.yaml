# Robustness sweep: plant mismatch (mass, inertia, thrust coefficient), channel disturbance amplitudes and IMU
# noise drawn per draw, the same draws for every controller (4 controllers x 3 seeds x 20 draws = 240 flights).
#   asmc-gcs campaign run robustness --in-process && asmc-gcs campaign report campaigns/robustness
name: robustness
scenarios: [paper-study]
controllers: [asmc, smc, fts, pid]
seeds: [1, 2, 3]
draws: 20
campaign_seed: 11
keep_worst: 5
rank_metric: attitude.rmse
params:
  uncertainty.mass_scale: {uniform: [0.8, 1.2]}                      # plant mass / nominal
  uncertainty.inertia_scale: {uniform: [1.0, 2.0]}                   # plant inertia / nominal (paper: 1.5)
  uncertainty.kt_scale: {uniform: [0.85, 1.15]}                      # thrust coefficient / nominal
  disturbance.channels.z.amplitude: {uniform: [0.0, 1.0]}            # m/s^2
  disturbance.channels.phi.amplitude: {uniform: [0.0, 1.0]}          # rad/s^2
  disturbance.channels.theta.amplitude: {uniform: [0.0, 1.0]}        # rad/s^2
  disturbance.channels.psi.amplitude: {uniform: [0.0, 0.2]}          # rad/s^2
  sensors.imu.gyro_noise_density_rad_s_rthz: {loguniform: [5.0e-5, 1.0e-3]}
  sensors.imu.accel_noise_density_m_s2_rthz: {loguniform: [1.0e-3, 2.0e-2]}
