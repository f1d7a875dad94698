# paper_harsh flown with a realistic elevator and realistic sensors (docs/scorecard.md cites
# where each value comes from): a 60 rad/s, 0.7-damped servo inside +-25 deg and 60 deg/s,
# a 5 ms transport delay; alpha, q, theta measured with noise and a 2 ms delay; the pitch
# acceleration INDI uses as the gyro differentiated at 1 kHz (sqrt(2) 1.15e-3 rad/s / 1 ms).
# The adaptive laws behind this actuator (docs/analysis.md, "Behind a real actuator"): the
# reference model hedged with the law's actuator model (adaptive.hedging, on by default),
# sigma-modification against the drift the sensor noise drives, and a projection box inside
# which the loop frozen at any corner is stable with this actuator (hfv-analyze reports it).
/**:
  ros__parameters:
    scenario: paper_realistic
    theta_c_deg: 3.27
    alpha_c_deg: 0.0
    q_c_deg_s: 0.0
    delta_iy: 0.2
    delta_mu_deg: 2.0
    duration_s: 20.0
    disturbance:
      profile: paper
    elevator_limit_deg: 25.0
    elevator_rate_limit_deg_s: 60.0
    elevator_delay_steps: 5
    elevator_bandwidth_rad_s: 60.0
    elevator_damping: 0.7
    sensor:
      noise_std: [3.5e-3, 1.15e-3, 3.5e-4]
      delay_steps: 2
      qdot_noise_std: 1.63
      qdot_delay_steps: 2
    adaptive:
      sigma: 20.0
      emod: 0.0
      theta1_max: [0.02, 0.002, 0.004]
      theta2_min: 0.8
      theta2_max: 1.25
