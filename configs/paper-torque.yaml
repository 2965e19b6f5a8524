# The paper's Section 5 with its disturbances read as torques d [N m] in eq. (1) (docs/reproduction.md).
scenario:
  name: paper-torque
  duration_s: 20.0
  dt_s: 0.001
  model: rigid-body
  disturbance_kind: torque
  initial_attitude_deg: [-2.0, 3.0, 1.0]
  reference_deg: ["15*sin(0.25*t)", "5*cos(0.25*t)", "5"]
  disturbance: ["2*(sin(t) + sin(1.5*t))", "2*(cos(t) + sin(0.5*t)*cos(0.8*t))", "2*sin(t)"]
plant:
  inertia: [0.16, 0.16, 0.32]
  inertia_uncertainty: [0.012, 0.012, 0.012]
controller:
  usde: {k: 0.01}
  funnel: {alpha_deg: 5.0, l: 0.6, gamma_deg: 0.3}
  gains: {k_theta: [1.0, 1.0, 1.0], k_omega: [4.0, 4.0, 4.0], cross_term_deg_s2: 0.0}
