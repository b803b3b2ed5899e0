"""vsgym: eye-in-hand visual-servoing research suite.

Core (pure numpy): ``vsgym.cameras``, ``vsgym.geometry``, ``vsgym.targets``,
``vsgym.freecam``. Analytic controllers: ``vsgym.controllers``. PyBullet environments:
``vsgym.envs``. Learning: ``vsgym.training``. Command line: ``vsgym --help``.
"""

__version__ = "0.1.0"
