"""The autopilot's parameters (as PX4's *_params.yaml): declared once, as data.

- ``parameters.toml``: every parameter, names written out in full, with its type, default,
  range, unit, description and, for an enumeration, the name of each value.
- ``declarations.py``: reads it (tomllib) into ``PARAMS`` (the ``ParamDef`` entries the MAVLink
  parameter protocol serves, ``ParamTable(PARAMS)``) and ``VALUE_NAMES``.
- ``settings.py``: ``NavSettings``, ``FailsafeSettings`` and the failsafe actions.
- ``binding.py``: parameter values to and from ``CoreConfig``, ``NavSettings``,
  ``FailsafeSettings``.
- ``cli.py``: ``--param NAME=VALUE`` and ``--params-file PATH``.
- ``docs.py``: docs/parameters.md (``python -m firmware_py.params.docs --markdown
  docs/parameters.md``).

Choices:
- The defaults are literal in parameters.toml, and equal to those of the code that owns
  them: CoreConfig's field defaults with the bundled ``default`` gains, NavSettings(),
  FailsafeSettings(); tests/unit/firmware_py/params/test_parameters.py fails, naming the
  parameter, when they disagree. So do the enumerations' value names and the enums
  (FDI_METHODS, RECONFIG_MODES, FailsafeAction, PlantAction).
- x and y share their position gains (POS_XY_*): the airframe is symmetric. The observer
  has one parameter per group, translational velocity [vx vy vz] (*_VEL) and body rate
  [p q r] (*_RATE): the paper's own split of K (0.1 / 0.05). ``values_from_core`` refuses a
  config the table cannot hold (x != y, a non-uniform group, a polynomial calibration).
- Floats are float32, what PARAM_VALUE carries. The core reads each float parameter as the
  shortest decimal that rounds to its float32, so 1.33 set over MAVLink is 1.33 in the
  core and a table at its defaults gives exactly CoreConfig's defaults.
- Home is not a parameter. A float32 latitude in degrees is off by up to ~1 m, and int32
  parameters travel exactly only within +-2**24 (C-cast encoding, mavlink/params.py) while
  degE7 needs +-9e8. Home stays a ``frames.Home`` given on the command line, as PX4 SITL
  takes it from PX4_HOME_LAT/LON/ALT rather than from parameters.
- FS_GCS_ACTION defaults to continue: with no GCS the mission goes on (PX4's NAV_DLL_ACT
  defaults to disabled too). FS_FAULT_ACTION defaults to continue: the AFTC is meant to
  fly the mission through a fault. FS_PLANT_ACTION defaults to holding the last rotor
  command: in lockstep the plant's time stops with its state, so holding loses nothing
  and a plant that stalled (debugger, loaded machine) resumes, where motors off would end
  the flight. FS_GPS_ACTION defaults to land after FS_GPS_TIMEOUT = 3 s without a fix fused
  (PX4 lands or descends when its position is lost in an autonomous mode): dead reckoning
  drifts, so the flight is ended while the drift is still small (docs/estimator.md).

The package imports nothing itself: import the module you need.
"""
