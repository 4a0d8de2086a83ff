"""Research tools that are not part of the product: each answers one question of a study in
``docs/studies/`` and runs as ``python -m explore.studies.<name>``."""
