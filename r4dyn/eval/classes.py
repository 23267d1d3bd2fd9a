"""Point class groups of the R4Dyn class-wise evaluation, from nuScenes lidarseg categories.

Groups (paper, tables 1, 7 and 8); a point may belong to several groups:

- 'Cars': vehicle.car.
- 'NP-Cars': cars whose attribute is non-parked (vehicle.moving or vehicle.stopped, SPEC section 3).
- 'Buses': vehicle.bus.bendy, vehicle.bus.rigid.
- 'Trucks': vehicle.truck (vehicle.trailer is only in 'Vehicles').
- 'Motorcycles': vehicle.motorcycle.
- 'Vehicles': every vehicle.* class except vehicle.ego: car, bus.*, truck, trailer, motorcycle,
  bicycle, construction, emergency.* .
- 'NP-Vehicles': vehicles with a non-parked attribute. Bicycles and motorcycles carry cycle.* attributes,
  not vehicle.*, so by the default ``non_parked`` set they are never NP; pass e.g.
  ``non_parked=NON_PARKED + ("cycle.with_rider",)`` for the alternative.
- 'Pedestrians': human.pedestrian.* .
- 'Objects': the object classes: movable_object.{barrier, debris, pushable_pullable, trafficcone} and
  static_object.bicycle_rack.
- 'Other': everything else: flat.*, static.*, noise, animal, vehicle.ego, and any unknown name.

Point attributes are those of the annotation (box) the point falls in; '' (or any other string) for
points without one.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
from numpy.typing import ArrayLike

from simradar.io.nuscenes import LIDARSEG_NAMES

GROUPS: tuple[str, ...] = (
    "Cars",
    "NP-Cars",
    "Buses",
    "Trucks",
    "Motorcycles",
    "Vehicles",
    "NP-Vehicles",
    "Pedestrians",
    "Objects",
    "Other",
)
NON_PARKED: tuple[str, ...] = ("vehicle.moving", "vehicle.stopped")
OBJECT_CLASSES: tuple[str, ...] = (
    "movable_object.barrier",
    "movable_object.debris",
    "movable_object.pushable_pullable",
    "movable_object.trafficcone",
    "static_object.bicycle_rack",
)

__all__ = ["GROUPS", "LIDARSEG_NAMES", "NON_PARKED", "OBJECT_CLASSES", "category_names", "group_masks"]


def category_names(categories: ArrayLike, index_table: Sequence[str] | Mapping[int, str] | None = None) -> np.ndarray:
    """Category names (N,) from names or from integer lidarseg indices.

    ``index_table`` maps index -> name (a sequence in index order, or a dict as read from
    category.json ``index``); default `LIDARSEG_NAMES`. Unknown indices become 'noise'.
    """
    arr = np.asarray(categories)
    if arr.dtype.kind in "iu":
        table = LIDARSEG_NAMES if index_table is None else index_table
        if isinstance(table, Mapping):
            lookup = {int(k): str(v) for k, v in table.items()}
        else:
            lookup = {i: str(v) for i, v in enumerate(table)}
        return np.array([lookup.get(int(i), "noise") for i in arr.ravel()], dtype=object).reshape(arr.shape)
    return arr.astype(str)


def group_masks(
    categories: ArrayLike,
    attributes: ArrayLike | None = None,
    index_table: Sequence[str] | Mapping[int, str] | None = None,
    non_parked: Sequence[str] = NON_PARKED,
) -> dict[str, np.ndarray]:
    """``{group: (N,) bool}`` for the 10 `GROUPS`.

    ``categories``: (N,) category names, or integer lidarseg indices resolved through ``index_table``.
    ``attributes``: (N,) attribute names per point ('' for none); None means no attributes (the NP
    groups are then empty).
    """
    names = category_names(categories, index_table)
    names = np.asarray(names, dtype=str)
    n = names.shape[0]
    if attributes is None:
        attr = np.full(n, "", dtype=str)
    else:
        attr = np.asarray(attributes, dtype=str)
        if attr.shape != names.shape:
            raise ValueError(f"attributes shape {attr.shape} != categories shape {names.shape}")
    np_attr = np.isin(attr, list(non_parked))

    cars = names == "vehicle.car"
    vehicles = np.char.startswith(names, "vehicle.") & (names != "vehicle.ego")
    pedestrians = np.char.startswith(names, "human.pedestrian.")
    objects = np.isin(names, OBJECT_CLASSES)
    return {
        "Cars": cars,
        "NP-Cars": cars & np_attr,
        "Buses": np.char.startswith(names, "vehicle.bus."),
        "Trucks": names == "vehicle.truck",
        "Motorcycles": names == "vehicle.motorcycle",
        "Vehicles": vehicles,
        "NP-Vehicles": vehicles & np_attr,
        "Pedestrians": pedestrians,
        "Objects": objects,
        "Other": ~(vehicles | pedestrians | objects),
    }
