import pytest
import torch

from controllers.base import Controller, registry
from controllers.conformance import ContractError, check_controller


@pytest.mark.parametrize("name", sorted(registry()))
def test_every_registered_controller_conforms(name):
    check_controller(registry()[name])


class _WrongShape(Controller):
    name = "wrong-shape"

    def act(self, obs):
        return torch.zeros(3)


class _NotPrivileged(Controller):
    name = "cheat"
    zero_delay = True

    def act(self, obs):
        return torch.zeros(obs.slopes.shape[0], self.calibration.n_actuators)


def test_checker_rejects_broken_controllers():
    with pytest.raises(ContractError, match=r"returned shape \(3,\); expected \(batch, n_actuators\)"):
        check_controller(_WrongShape)
    with pytest.raises(ContractError, match="zero_delay is only allowed with privileged"):
        check_controller(_NotPrivileged)
