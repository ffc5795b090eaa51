"""Entry point of the ``ccmc`` command: imports every command module, then runs the app."""

from __future__ import annotations

# one import line per command module (whoever adds a command adds its line), so no sorting
# isort: off
from ccmc.cli import fk, schema, validate  # noqa: F401  (registers commands)
from ccmc.cli import import_urdf  # noqa: F401  (registers import-urdf)
from ccmc.cli import teleop  # noqa: F401  (registers teleop)
from ccmc.cli import simulate  # noqa: F401  (registers simulate)
from ccmc.cli import reproduce  # noqa: F401  (registers reproduce)
from ccmc.cli import bench  # noqa: F401  (registers bench)
from ccmc.cli import replay  # noqa: F401  (registers replay)
from ccmc.cli import sweep  # noqa: F401  (registers sweep)
from ccmc.cli import view  # noqa: F401  (registers view)

# isort: on
from ccmc.cli.app import app


def main() -> None:
    app()


if __name__ == "__main__":
    main()
