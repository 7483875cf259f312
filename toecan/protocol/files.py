"""Where the protocol files are and how they load: the EDS object dictionaries and the DBC.

The files in ``eds/`` and ``dbc/`` are the single source of truth of the v1
contract; every loader here finds them in a source checkout, an editable
install and an installed wheel alike.
"""

from __future__ import annotations

import functools
from pathlib import Path
from typing import TYPE_CHECKING

from .cia301 import _check_node_id

if TYPE_CHECKING:  # imported lazily: loading cantools/canopen costs ~0.3 s
    import canopen
    import cantools.database

__all__ = ["data_path", "SENSOR_EDS", "SENSOR_SIM_EDS", "MASTER_EDS", "DBC_FILE", "sensor_od", "master_od", "dbc"]


def _data_root() -> Path:
    here = Path(__file__).resolve().parent.parent  # toecan/
    packaged = here / "_data"  # an installed wheel carries dbc/ and eds/ here
    if packaged.is_dir():
        return packaged
    return here.parent  # a source checkout or an editable install


def data_path(relative: str) -> Path:
    """Path of a protocol file, e.g. ``data_path("eds/toe_sensor.eds")``.

    Works from a source checkout, an editable install and an installed wheel.
    """
    path = _data_root() / relative
    if not path.exists():
        raise FileNotFoundError(f"toecan protocol file {relative!r} not found (looked in {path.parent})")
    return path


SENSOR_EDS = "eds/toe_sensor.eds"
SENSOR_SIM_EDS = "eds/toe_sensor_sim.eds"
MASTER_EDS = "eds/toe_master.eds"
DBC_FILE = "dbc/toecan.dbc"


def sensor_od(node_id: int, simulated: bool = False) -> canopen.ObjectDictionary:
    """A fresh object dictionary of a wheel sensor (the simulated one has 0x5F00–0x5FFF too).

    Fresh on every call: canopen nodes keep state in their dictionary objects.
    """
    import canopen

    return canopen.import_od(str(data_path(SENSOR_SIM_EDS if simulated else SENSOR_EDS)), _check_node_id(node_id))


def master_od(node_id: int = 0x10) -> canopen.ObjectDictionary:
    """A fresh object dictionary of the alignment master."""
    import canopen

    return canopen.import_od(str(data_path(MASTER_EDS)), _check_node_id(node_id))


@functools.lru_cache(maxsize=1)
def dbc() -> cantools.database.can.Database:
    """The project DBC, loaded once in strict mode (treat it as read-only)."""
    import cantools

    db = cantools.database.load_file(str(data_path(DBC_FILE)), strict=True)
    assert isinstance(db, cantools.database.can.Database)  # a .dbc file loads as a CAN database
    return db
