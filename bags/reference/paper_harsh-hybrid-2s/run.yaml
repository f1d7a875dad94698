scenario: paper_harsh
law: hybrid
seed: 0
parameters:
  vehicle.mass_kg: 9295.44
  vehicle.iy0_kg_m2: 75673.8
  vehicle.wing_area_m2: 28.87
  vehicle.span_m: 9.144
  vehicle.rho_kg_m3: 1.22
  vehicle.speed_m_s: 5104.41
  vehicle.gravity_m_s2: 9.806
  vehicle.thrust_p0: 15.1
  vehicle.alpha0_deg: 3.25
  vehicle.mu_ide_deg: 0.0
  vehicle.l_xs_m: 0.0
  aero.cz_a: 0.010825479930191973
  aero.cz_de: 0.0
  aero.cm_a: 6.013961605584642e-05
  aero.cm_de: 0.0005095986038394416
  aero.cm_ad: 0.0
  aero.cm_q: -0.11685
  delta_iy: 0.2
  delta_mu_deg: 2.0
  seed: 0
  control_rate_hz: 1000.0
  physics_substeps: 2
  duration_s: 2.0
  x0:
  - 0.0
  - 0.0
  - 0.0
  disturbance.profile: paper
  disturbance_scale: 1.0
  disturbance.enabled: true
  disturbance.amplitude:
  - 0.0
  - 0.0
  - 0.0
  disturbance.frequency_rad_s:
  - 0.0
  - 0.0
  - 0.0
  disturbance.phase_rad:
  - 0.0
  - 0.0
  - 0.0
  disturbance.bias:
  - 0.0
  - 0.0
  - 0.0
  disturbance.start_s: 0.0
  mode: lockstep
  step_timeout_s: 5.0
  lockstep.on_timeout: end
  lockstep.wait_for:
  - controller
  - disturbance_injector
  elevator_limit_deg: 0.0
  elevator_rate_limit_deg_s: 0.0
  autostart: true
  theta_c_deg: 3.27
  alpha_c_deg: 0.0
  q_c_deg_s: 0.0
  law: hybrid
  cascade.w_theta: 2.0
  cascade.w_q: 20.0
  cascade.dhat_dot_tau_steps: 2.0
  literal.k:
  - 40.0
  - 0.6
  - 40.0
  adaptive.r1:
  - 0.5
  - 0.5
  - 0.5
  adaptive.r2: 20.0
  adaptive.q0: 10.0
  adaptive.p_source: auto
  adaptive.theta2_min: 0.5
  adaptive.theta2_max: 2.0
  adaptive.theta1_max: 1.0
  observer.phi:
  - 2.0
  - 2.0
  - 2.0
  observer.eps: 0.01
  observer.form: standard
  observer.switching: tanh
  indi.filter_tau_s: 0.0
  metrics.band_pct: 2.0
  metrics.ess_window_s: 2.0
  metrics.channels:
  - theta
