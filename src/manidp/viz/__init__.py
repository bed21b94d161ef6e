"""Pictures: manipulability profiles over time, ellipsoid projections, the SPD cone."""

from manidp.viz.profiles import plot_eigenvalue_profiles, plot_ellipsoid_projections, plot_spd_cone

__all__ = ["plot_eigenvalue_profiles", "plot_ellipsoid_projections", "plot_spd_cone"]
