"""Success-rate statistics, re-exported from `manidp.utils.stats` (they moved there so that the
lower layers, e.g. `manidp.sim.validate`, can give intervals too)."""

from manidp.utils.stats import PairedTest, RateInterval, mcnemar_exact, wilson_interval

__all__ = ["PairedTest", "RateInterval", "mcnemar_exact", "wilson_interval"]
