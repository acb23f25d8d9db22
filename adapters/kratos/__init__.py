"""Kratos Multiphysics DEMApplication 10.4.4: one folder (adapter, inputs, reader, mapping, driver).

The engine runs under the interpreter of its own virtual environment (``$DEMXVAL_KRATOS_PYTHON``,
default ``/opt/demxval-kratos/bin/python``, created by scripts/setup.sh) so that Kratos' pinned
wheels never meet the harness's packages. The job's files are the fixed driver
(``kratos_driver.py``, the same for every scene), ``stage_rules.py`` (its watchdog),
``scenario.json``, ``settings.json`` and Kratos' own inputs (model parts, materials, project
parameters) written by :mod:`.inputs`; :mod:`.reader` turns the driver's CSV files into the
canonical tables, and :mod:`.mapping` holds every parameter mapping.
"""

from .adapter import KratosAdapter

__all__ = ["KratosAdapter"]
