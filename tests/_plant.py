"""Shared by the plant and metrics tests: a ci plant without turbulence or noise."""

from scenarios import load_scenario
from suite.plant import Plant


def quiet_plant(**kw) -> Plant:
    """ci plant with negligible turbulence (r0 = 1 km) and no noise."""
    s = load_scenario("mag0", "ci", ["plant.atmosphere.r0_m=1000.0", "plant.wfs.photon_noise=false",
                                     "plant.wfs.read_noise_e=0.0"])
    return Plant(s.plant, **kw)
