"""Contacts on the Coulomb cone: how many of a packing's contacts are (nearly) sliding.

A Coulomb-capped tangential spring holds |Ft| <= mu |Fn|; a contact at the cap slides at any
further tangential load, so a packing with many contacts on the cone responds non-linearly at
any drive amplitude (issue 20: the reloaded, damped-settled packings). The engines' contact
tables (:class:`demxval.scenarios.packing.Contacts`, written at the end of a stage that asks for
``contacts = true``) give |Fn| and |Ft| per contact; a packing file alone cannot (it keeps no
tangential history).

Definition
----------
near-cone fraction
    Among the contacts with |Fn| > 0 (a contact with no normal force has no cone: left out), the
    fraction with |Ft| > threshold mu |Fn|. ``mu`` is the scene's friction coefficient
    (``contact.friction``: one value for particle-particle and particle-wall contacts). The
    default threshold 0.98 is issue 20's.
"""

from __future__ import annotations

import numpy as np

from ..scenarios.packing import Contacts
from .base import Measurement

#: issue 20's "near the cone": |Ft| > 0.98 mu |Fn|
NEAR_CONE = 0.98


def near_cone_fraction(contacts: Contacts, mu: float, threshold: float = NEAR_CONE,
                       walls: bool = True) -> tuple[Measurement, Measurement]:
    """The fraction of contacts with |Ft| > ``threshold`` ``mu`` |Fn|, and how many they are.

    Parameters
    ----------
    contacts : Contacts
        A contact table (i, j, |Fn|, |Ft|).
    mu : float
        The Coulomb friction coefficient of the contacts (> 0).
    threshold : float
        Fraction of the cone, in (0, 1].
    walls : bool
        Count particle-wall contacts (``j < 0``) too; False: particle-particle only.

    Returns
    -------
    (Measurement, Measurement)
        ``near_cone_fraction`` [1] (NaN when no contact carries a normal force) and
        ``near_cone_contacts`` [1], the count, whose note says out of how many.
    """
    if not mu > 0 or not 0 < threshold <= 1:
        raise ValueError(f"mu = {mu!r}, threshold = {threshold!r}: needs mu > 0 and 0 < threshold <= 1")
    keep = contacts.fn > 0
    if not walls:
        keep &= ~contacts.wall
    fn, ft = contacts.fn[keep], contacts.ft[keep]
    near = int(np.count_nonzero(ft > threshold * mu * fn))
    total = len(fn)
    what = f"|Ft| > {threshold:g} mu |Fn|, mu = {mu:g}, {'all' if walls else 'particle-particle'} contacts"
    fraction = near / total if total else float("nan")
    return (Measurement("near_cone_fraction", fraction, "1", None, f"{what}: {near} of {total}"),
            Measurement("near_cone_contacts", float(near), "1", None,
                        f"{what}; {total} with |Fn| > 0, {len(contacts) - int(np.count_nonzero(contacts.fn > 0))} "
                        "with |Fn| = 0 left out"))
