"""The PX4 flavour of the mock: Commander's and the offboard link's rules (``rules``), its parameters
(``params``), and mc_att_control / mc_rate_control (``control``)."""
