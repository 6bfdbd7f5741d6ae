"""PO4AO: policy optimisation for AO (Nousiainen et al. 2022), the authors' real-time successor to PETS."""

from .controller import PO4AO

__all__ = ["PO4AO"]
