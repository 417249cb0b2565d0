# The robustness sweep (robustness-sweep.yaml) refined where it broke: between the last level every controller
# held and the first none did (mass 1-1.25, thrust coefficient 0.75-1, disturbance 1-2), and over the inertia
# levels where the controllers part (1-2). One seed: in robustness-sweep every point's three seeds (they change
# only the sensor noise) gave the same outcome for every controller. 4 controllers x 1 seed x 16 points = 64
# in-process flights (about 10 min on two workers of this shared machine).
#   asmc-gcs campaign run robustness-sweep-fine --in-process --workers 2
#   asmc-gcs campaign report campaigns/robustness-sweep-fine --metrics z_rmse,phi_rmse,theta_rmse,psi_rmse,attitude_rmse
name: robustness-sweep-fine
scenarios: [paper-study-rig]
controllers: [asmc, smc, fts, pid]
seeds: [1]
keep_worst: 3
rank_metric: attitude.rmse
sweep:
  mass:
    keys: [uncertainty.mass_scale]
    levels: [1.0, 1.05, 1.1, 1.15, 1.2]
  inertia:
    keys: [uncertainty.inertia_scale]
    levels: [1.0, 1.1, 1.2, 1.35, 1.75]
  thrust_coefficient:
    keys: [uncertainty.kt_scale]
    levels: [0.8, 0.85, 0.9, 0.95, 1.0]
  disturbance:
    keys: [disturbance.channels.z.amplitude, disturbance.channels.phi.amplitude,
           disturbance.channels.theta.amplitude, disturbance.channels.psi.amplitude]
    levels: [1.0, 1.25, 1.5, 1.75]
