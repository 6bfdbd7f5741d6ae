"""PETS's settings: the one source of every default of the model, the training and the planner.

The paper's values where it states one (Nousiainen et al. 2021, table 2 and §3); the `ci`
and `quick` profiles override the planner sizes, the epochs and the window
(``scenarios/profiles/*.toml``). ``docs/CONTROLLERS.md`` tables each setting's source.
"""

from dataclasses import dataclass
from typing import Literal

from suite.config import require
from ..base import Settings

__all__ = ["PETSSettings", "Space"]

#: a space the reward or the sampling works in: ``voltage`` the actuators' voltages (the
#: paper's), ``modal`` the KL coefficients (pupil rms in m each)
Space = Literal["voltage", "modal"]


@dataclass(frozen=True)
class PETSSettings(Settings):
    # the dynamics model: an ensemble of small CNNs
    members: int = 3  # ensemble size
    hidden: int = 8  # feature maps of each hidden layer
    action_input: bool = True  # the action a_t is an input channel (false: its weights stay 0)
    predict_change: bool = True  # the mean is of r_{t+1} − r_t (Chua et al.), else of r_{t+1}
    linear_skip: bool = True  # one first-layer map per member bypasses the hidden layers (a linear path)
    # training, after each episode
    epochs: int = 40
    batch_size: int = 64  # samples per member and Adam step
    learning_rate: float = 1e-3  # Adam's step size
    window_frames: int = 8000  # the last frames trained on
    reinitialise: bool = True  # a new model each episode (false: train the last one on)
    # the first episode's exploration
    first_episode: Literal["integrator", "random"] = "integrator"  # integrator + noise, or random voltages
    explore_std_m: float = 50e-9  # std of the Gaussian voltages (m), projected on the control space
    integrator_gain: float = 0.0  # the integrator's gain while exploring; 0: its tuned gain
    # the CEM planner
    particles: int = 2000  # rounded up to a multiple of members
    elites: int = 200
    iterations: int = 20
    horizon: int = 2  # frames planned ahead
    init_std: float = 1.0  # the sampling std at each step's start, in units of the action scale
    initial_mean: Literal["previous", "zero"] = "previous"  # the previous action a_{t−1} (the paper's), or 0
    #: how r̂ is taken from N(μ, σ²): ``mean`` r̂ = μ; ``expected`` ranked by −E‖r̂‖²;
    #: ``common`` / ``particle`` r̂ = μ + σε with one ε per member / per particle
    propagation: Literal["mean", "expected", "common", "particle"] = "mean"
    member_average: bool = True  # each candidate through every member, ranked by their mean reward
    reward: Space = "voltage"  # −‖C·w‖² (the paper's), or −‖B⁺C·w‖² on the KL coefficients
    sampling: Space = "voltage"  # i.i.d. per actuator projected with P (the paper's), or per KL coefficient
    # speed only: the same numbers up to float rounding
    compile: bool = False  # torch.compile of the network's head (needs a C++ compiler on CPU)
    cpu_kernel: bool = False  # the planner's reward through one compiled C++ kernel (CPU)

    def check(self, key):
        for name in ("members", "hidden", "epochs", "batch_size", "window_frames", "particles", "elites",
                     "iterations", "horizon"):
            require(getattr(self, name) >= 1, f"{key}.{name}", f"must be ≥ 1, got {getattr(self, name)}")
        for name in ("learning_rate", "init_std"):
            require(getattr(self, name) > 0, f"{key}.{name}", f"must be > 0, got {getattr(self, name)}")
        require(self.explore_std_m >= 0, f"{key}.explore_std_m", f"must be ≥ 0, got {self.explore_std_m}")
        require(self.integrator_gain >= 0, f"{key}.integrator_gain", f"must be ≥ 0, got {self.integrator_gain}")

    def network(self) -> dict:
        """The ensemble's constructor arguments (``ProbabilisticEnsemble(**s.network())``)."""
        return {"members": self.members, "hidden": self.hidden, "action_input": self.action_input,
                "predicts_change": self.predict_change, "linear_skip": self.linear_skip}
