"""funnelpilot: USDE + funnel attitude control (Gao, Zhen, Zhang and Liu, 2022) for multicopters over MAVLink."""

__version__ = "0.1.0"
