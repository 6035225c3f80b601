"""Samplers of the stochastic completers, as separate pieces that compose with any network
(STYLE: a scheduler knows nothing about the network, the network nothing about the steps):

- :mod:`~flatlands.sampling.signal`: floor maps <-> the signal in [-1, 1] the samplers move;
- :mod:`~flatlands.sampling.schedules`: the DDPM cosine noise schedule and DDIM time steps;
- :mod:`~flatlands.sampling.guidance`: classifier-free guidance in one batched forward;
- :mod:`~flatlands.sampling.clamping`: per-step evidence clamping along the sample's noise;
- :mod:`~flatlands.sampling.ddim`: the deterministic DDIM sampler (eta = 0);
- :mod:`~flatlands.sampling.heun`: Heun's second-order ODE solver from t = 0 to 1;
- :mod:`~flatlands.sampling.euler`: Euler's first-order solver (one evaluation per step);
- :mod:`~flatlands.sampling.counting`: network-function-evaluation (NFE) counting.
"""

from flatlands.sampling.clamping import EvidenceClamp
from flatlands.sampling.counting import CountedFunction
from flatlands.sampling.ddim import PREDICTIONS, ddim_sample
from flatlands.sampling.euler import euler_solve
from flatlands.sampling.guidance import classifier_free_guidance, null_condition
from flatlands.sampling.heun import heun_solve
from flatlands.sampling.schedules import CosineSchedule, ddim_timesteps
from flatlands.sampling.signal import floor_probability, to_signal

__all__ = [
    "PREDICTIONS", "CosineSchedule", "CountedFunction", "EvidenceClamp", "classifier_free_guidance",
    "ddim_sample", "ddim_timesteps", "euler_solve", "floor_probability", "heun_solve",
    "null_condition",
    "to_signal",
]
