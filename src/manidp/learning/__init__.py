"""Learning of manipulability profiles: SPD-GMM / time-driven SPD-GMR and the flat GMM-GMR baseline;
`VectorGMM`, the flat time-driven GMM/GMR of any vector (joint trajectories), with BIC selection."""

from manidp.learning.euclidean_gmm import EuclideanGMM
from manidp.learning.spd_gmm import SPDGMM
from manidp.learning.vector_gmm import VectorGMM, select_by_bic

__all__ = ["SPDGMM", "EuclideanGMM", "VectorGMM", "load_profile_model", "select_by_bic"]


def load_profile_model(path: str) -> SPDGMM | EuclideanGMM:
    """Load either model type from its JSON file, by the file's `format` field."""
    from manidp.errors import FileFormatError
    from manidp.utils.io import read_json

    data = read_json(path, "profile model")
    kinds = {"manidp.SPDGMM": SPDGMM, "manidp.EuclideanGMM": EuclideanGMM}
    fmt = data.get("format") if isinstance(data, dict) else None
    if fmt not in kinds:
        raise FileFormatError(f"{path} holds format {fmt!r}; expected one of {sorted(kinds)}")
    return kinds[fmt].from_dict(data, source=str(path))
