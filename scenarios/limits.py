"""The bounds of a scenario's sizes (steps, records, particles, list lengths, text): one leaf module.

The model declares its fields with them, the geometry checks and the packing reader bound what they
read by them; kept apart so that those modules need not import the model (which calls them).
"""

#: most steps of a run or a stage: LAMMPS and LIGGGHTS refuse a `run N` above 2^31 - 1
MAX_STEPS = 2**31 - 1
#: most records a probe may write over a run (a particle probe writes one row per particle each)
MAX_RECORDS = 10**6
#: most rows of particle output a run may write (records x particles): ~10 GB of dump text
MAX_ROWS = 10**8
#: most particles in a scene (25 x the reference study's 4100 beads)
MAX_PARTICLES = 100_000
#: most entries of the small lists (materials, walls, stages, probes, assumptions, sources)
MAX_ITEMS = 64
#: longest free text (description, one assumption)
MAX_TEXT = 2000
#: longest provenance record (one entry of ``sources``, as JSON)
MAX_SOURCE = 20_000
#: most quantities one family varies (its ``[[family.vary]]`` tables)
MAX_SWEPT = 4
