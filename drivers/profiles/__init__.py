"""The built-in device profiles (``*.toml``) and the robot-specific data they carry.

The TOML files are read by :mod:`drivers.profile`; :mod:`drivers.profiles.icub_can` gives the iCub's
CAN placement of the built-in ``sim`` profile to code that builds a joint bus without a profile.
"""
