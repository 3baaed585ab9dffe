"""asdem: calibrate DEM soil models against acoustic measurements, on LIGGGHTS.

The import package is ``orchestrator``; the command is ``asdem``. SI units throughout.
"""

__version__ = "0.1.0"
