"""``mavtrack experiment``: the paper's protocol from one TOML spec (§4.2), on Ray or not.

- :mod:`~mavtrack.experiment.spec`: the spec and its TOML form;
- :mod:`~mavtrack.experiment.runner`: the jobs, their folders, Ray tasks or a sequential
  loop, resume;
- :mod:`~mavtrack.experiment.report`: Tables 2-5 and the held-out table beside the paper;
- :mod:`~mavtrack.experiment.figures`: the paper's figures (matplotlib) and replays.
"""

from pathlib import Path

SPECS_DIR = Path(__file__).parent / "specs"
"""Built-in specs: ``paper`` (full scale), ``reduced`` (about 2 h on 2 cores), ``tiny``."""
