"""The benchmark behind `manidp bench`: Table I, Table II, the pictures and the report."""
