"""The ArduCopter flavour of the mock: GUIDED's rules (``rules``), its parameters (``params``), and
AC_AttitudeControl with its rate PIDs (``attitude_control``, ``rate_control``)."""
