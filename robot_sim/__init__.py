"""Simulated mobile robot: unicycle kinematics with the Table 1 limits, a 2-D LRF ray caster,
footprint collision, and TOML worlds (Masaki & Motoi 2020, section II-B, Table 1, Fig. 8).

Pure math, no I/O besides reading world files:

* :mod:`robot_sim.params`     -- ``RobotParams`` (``[robot]``) and ``LrfParams`` (``[lrf]``)
* :mod:`robot_sim.kinematics` -- ``RobotState``, ``step``, ``stop_step``
* :mod:`robot_sim.world`      -- ``World.load``, ``load_world``, ``world_path``
* :mod:`robot_sim.lrf`        -- ``cast``, ``Scan``, ``scan_to_points``
* :mod:`robot_sim.collision`  -- ``collides``, ``clearance``, ``path_clearance``

See ``robot_sim/README.md`` for the conventions and choices.
"""
