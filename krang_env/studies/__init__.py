"""Studies over the whole stack: the comparison of the reference and learned balancers
(:mod:`~krang_env.studies.comparison`) and the report's studies
(:mod:`~krang_env.studies.reproduce`)."""
