# The demo scenario: a small quadrotor (about 1.5 kg, 0.45 m motor-to-motor), SI units, flown over MAVLink by the
# USDE-funnel law through the autopilot's own body-rate loop. Disturbance: torques from a gusty wind [N m].
scenario:
  name: demo
  duration_s: 20.0
  dt_s: 0.004                       # control period [s] = ATTITUDE period of the mock (250 Hz)
  model: rigid-body
  disturbance_kind: torque
  initial_attitude_deg: [0.0, 0.0, 0.0]
  reference_deg: ["10*sin(0.5*t)", "8*cos(0.4*t) - 8", "20*sin(0.2*t)"]
  disturbance: ["0.05*sin(1.3*t) + 0.02*sin(4.1*t)", "0.04*cos(0.9*t) + 0.02", "0.01*sin(0.7*t)"]
plant:
  inertia: [0.029, 0.029, 0.055]           # nominal J_Theta known to the controller [kg m^2]
  inertia_uncertainty: [0.004, 0.004, 0.006]  # J* unknown to it [kg m^2]
  torque_limit_nm: [3.0, 3.0, 1.0]
controller:
  usde: {k: 0.02}
  funnel: {alpha_deg: 10.0, l: 1.0, gamma_deg: 1.5}
  gains: {k_theta: [2.0, 2.0, 1.5], k_omega: [10.0, 10.0, 6.0], cross_term_deg_s2: 1.0}
metrics:
  convergence_threshold_deg: 0.25   # |e| band for the convergence time (the funnel's gamma is 1.5 deg)
offboard:
  rate_loop_time_constant_s: [0.07, 0.07, 0.3]
  rate_limit_deg_s: [220.0, 220.0, 200.0]
  hover_thrust: 0.5
  tilt_compensation: true
  attitude_rate_hz: 250.0
  stale_timeout_s: 0.5
  on_exit: hold
mock:
  rate_gains:                      # the autopilot's own rate loop (PX4 MC_*RATE_* style, normalized torque out)
    p: [0.15, 0.15, 0.2]
    i: [0.2, 0.2, 0.1]
    d: [0.003, 0.003, 0.0]
    ff: [0.0, 0.0, 0.0]
  torque_per_unit_nm: [3.0, 3.0, 1.0]   # torque at normalized torque 1 [N m]
