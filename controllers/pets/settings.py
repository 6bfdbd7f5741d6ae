"""PETS's settings: the one source of every default of the model, the training and the planner.

The paper's values where it states one (Nousiainen et al. 2021, table 2 and §3); the
profiles override the epochs, ``quick`` the planner sizes, ``ci`` turns on the CPU kernel
(``scenarios/profiles/*.toml``). ``docs/CONTROLLERS.md`` tables each setting's source.
"""

from dataclasses import dataclass
from typing import Literal

from suite.config import require
from ..base import Settings

__all__ = ["PETSSettings"]

@dataclass(frozen=True)
class PETSSettings(Settings):
    # the dynamics model: an ensemble of small CNNs, or least squares of the same inputs
    #: ``network`` the paper's CNNs trained by Gaussian NLL; ``linear`` one least-squares 3 × 3
    #: kernel on the same inputs (the paper's §5 alternative: "a much simpler linear model")
    model: Literal["network", "linear"] = "network"
    members: int = 3  # ensemble size
    hidden: int = 8  # feature maps of each hidden layer
    action_input: bool = True  # the action a_t is an input channel (false: its weights stay 0)
    predict_change: bool = True  # the mean is of r_{t+1} − r_t (Chua et al.), else of r_{t+1}
    #: one first-layer map per member bypasses the hidden layers (a linear path); training starts
    #: from it set to the least-squares model, the hidden path's output at 0
    linear_skip: bool = True
    # training, after each episode
    epochs: int = 40
    batch_size: int = 64  # samples per member and Adam step
    learning_rate: float = 1e-3  # Adam's step size
    weight_decay: float = 3e-5  # Adam's L2 weight decay (mbrl-lib's PETS model_wd)
    holdout: float = 0.1  # the last fraction of the window held out for early stopping
    patience: int = 25  # epochs without a 1 % held-out improvement before training stops (mbrl-lib's)
    #: the last frames trained on; 0: every frame so far (the paper's Algorithm 1, the reference
    #: codes' replay buffer): a window that forgets the learning episodes loses the data that
    #: identify the DM's response (docs/notes/2026-12-20-pets-window.md)
    window_frames: int = 0
    reinitialise: bool = True  # a new model each episode (false: train the last one on)
    # the first episode's exploration
    first_episode: Literal["integrator", "random"] = "integrator"  # integrator + noise, or random voltages
    #: std of the Gaussian voltages (m), projected on the control space: 200 nm, where 50 nm left the
    #: first model unidentified (its loop unstable at mag10 and under 28 % MR; docs/notes/2026-12-20-pets-exploration.md)
    explore_std_m: float = 200e-9
    integrator_gain: float = 0.0  # the integrator's gain while exploring; 0: its tuned gain
    # the planner
    #: ``cem`` the paper's cross-entropy method; ``optimal`` the closed-form optimum of the same
    #: reward through the linear model (needs ``model = "linear"``): the planner-ceiling yardstick in closed loop
    planner: Literal["cem", "optimal"] = "cem"
    particles: int = 2000  # rounded up to a multiple of members
    elites: int = 200
    iterations: int = 20
    horizon: int = 2  # frames planned ahead
    init_std_m: float = 600e-9  # the sampling std of each actuator's increment at each step's start (m)
    cem_alpha: float = 0.1  # μ, σ² ← α·(old) + (1 − α)·(elites'): mbrl-lib's smoothing
    min_std_m: float = 0.1e-9  # CEM stops once every sampling std is below this (m)
    #: each step's initial mean: ``previous`` a_{t−1} for every step of the horizon (the
    #: paper's), ``zero``, or ``shift`` the previous plan moved one step on, 0 at its end (the
    #: reference codes')
    initial_mean: Literal["previous", "zero", "shift"] = "zero"
    #: how r̂ is taken from N(μ, σ²): ``mean`` r̂ = μ; ``particle`` r̂ = μ + σε, one ε per
    #: particle (Chua et al.'s trajectory sampling)
    propagation: Literal["mean", "particle"] = "mean"
    action_penalty: float = 0.0  # λ: the reward −Σ_h (‖r̂‖² + λ‖a‖²), in voltage; 0 the paper's
    member_average: bool = True  # each candidate through every member, ranked by their mean reward
    # speed only: the same numbers up to float rounding
    compile: bool = False  # torch.compile of the network's head (needs a C++ compiler on CPU)
    cpu_kernel: bool = False  # on CPU the planner's reward through one compiled C++ kernel (CUDA: the torch path)

    def check(self, key):
        for name in ("members", "hidden", "epochs", "patience", "batch_size", "particles", "elites",
                     "iterations", "horizon"):
            require(getattr(self, name) >= 1, f"{key}.{name}", f"must be ≥ 1, got {getattr(self, name)}")
        require(self.window_frames >= 0, f"{key}.window_frames", f"must be ≥ 0 (0: every frame), got {self.window_frames}")
        for name in ("learning_rate", "init_std_m"):
            require(getattr(self, name) > 0, f"{key}.{name}", f"must be > 0, got {getattr(self, name)}")
        require(0 <= self.holdout < 0.5, f"{key}.holdout", f"must be in [0, 0.5), got {self.holdout}")
        require(self.weight_decay >= 0, f"{key}.weight_decay", f"must be ≥ 0, got {self.weight_decay}")
        require(self.model == "network" or self.linear_skip, f"{key}.linear_skip",
                "the linear model is the linear skip map: set linear_skip = true")
        require(self.planner == "cem" or self.model == "linear", f"{key}.planner",
                'the optimal planner needs an affine model: set model = "linear"')
        require(0 <= self.cem_alpha < 1, f"{key}.cem_alpha", f"must be in [0, 1), got {self.cem_alpha}")
        require(self.action_penalty >= 0, f"{key}.action_penalty", f"must be ≥ 0, got {self.action_penalty}")
        require(self.min_std_m >= 0, f"{key}.min_std_m", f"must be ≥ 0, got {self.min_std_m}")
        require(self.explore_std_m >= 0, f"{key}.explore_std_m", f"must be ≥ 0, got {self.explore_std_m}")
        require(self.integrator_gain >= 0, f"{key}.integrator_gain", f"must be ≥ 0, got {self.integrator_gain}")

    def network(self) -> dict:
        """The ensemble's constructor arguments (``ProbabilisticEnsemble(**s.network())``)."""
        return {"members": self.members, "hidden": self.hidden, "action_input": self.action_input,
                "predicts_change": self.predict_change, "linear_skip": self.linear_skip}
