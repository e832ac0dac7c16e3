"""Type stubs of the compiled core (granusph._core)."""

from typing import Optional, Sequence, Tuple

import numpy as np
from numpy.typing import NDArray

__version__: str
MAX_SAFE_CFL: float
MAX_CFL: float
MAX_THREADS: int

def compute_probe(threads: int, iterations: int) -> float: ...
def memory_probe(threads: int, megabytes: int, passes: int) -> float: ...

class DruckerPrager:
    def __new__(cls, *, density: float, youngs_modulus: float, poisson_ratio: float,
                friction_angle: float, dilation_angle: float = 0.0, cohesion: float = 0.0,
                match: str = "plane_strain") -> "DruckerPrager": ...
    density: float
    youngs_modulus: float
    poisson_ratio: float
    friction_angle: float
    dilation_angle: float
    cohesion: float
    match: str
    alpha_phi: float
    alpha_psi: float
    kappa: float
    bulk_modulus: float
    shear_modulus: float
    wave_speed: float
    def _update(self, f: NDArray[np.float64], be: NDArray[np.float64], plane_strain: bool
                ) -> Tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.uint8]]: ...
    def _yield_function(self, tau: NDArray[np.float64]) -> NDArray[np.float64]: ...
    def _elastic_state_from_stress(self, tau: NDArray[np.float64], plane_strain: bool
                                   ) -> NDArray[np.float64]: ...

class Simulation:
    def __new__(cls, dim: int = 2, *, particle_spacing: float,
                smoothing_length: Optional[float] = None,
                gravity: Optional[Sequence[float]] = None, cfl: float = 0.2,
                dt: Optional[float] = None, allow_large_dt: bool = False,
                gradient_correction: bool = False, skin: float = 0.1,
                reorder: bool = True,
                domain: Optional[Tuple[Sequence[float], Sequence[float]]] = None,
                symmetry_planes: Optional[Sequence[Tuple[int, float]]] = None,
                artificial_viscosity: Tuple[float, float] = (0.0, 0.0),
                gravity_ramp: float = 0.0,
                store_kernel_gradients: bool = False,
                wall_contact: float = 0.0, min_density_ratio: float = 0.0,
                threads: Optional[int] = None) -> "Simulation": ...
    dim: int
    time: float
    step_count: int
    dt: float
    cfl_time_step: Optional[float]
    threads: int
    particle_spacing: float
    smoothing_length: float
    gravity: list
    symmetry_planes: list
    artificial_viscosity: Tuple[float, float]
    wall_contact: float
    min_density_ratio: float
    n_sediment: int
    n_walls: int
    positions: NDArray[np.float64]
    velocities: NDArray[np.float64]
    accelerations: NDArray[np.float64]
    density: NDArray[np.float64]
    masses: NDArray[np.float64]
    cauchy_stress: NDArray[np.float64]
    kirchhoff_stress: NDArray[np.float64]
    plastic: NDArray[np.bool_]
    apex: NDArray[np.bool_]
    wall_positions: NDArray[np.float64]
    wall_stress: NDArray[np.float64]
    wall_groups: NDArray[np.uint32]
    def _add_sediment(self, positions: NDArray[np.float64], material: DruckerPrager,
                      initial_stress: str = "geostatic",
                      stress: Optional[NDArray[np.float64]] = None) -> int: ...
    def _add_wall(self, positions: NDArray[np.float64],
                  times: Optional[NDArray[np.float64]] = None,
                  displacements: Optional[NDArray[np.float64]] = None) -> int: ...
    def _step(self, n: int = 1) -> None: ...
    def _set_velocities(self, velocities: NDArray[np.float64]) -> None: ...
    def prepare(self) -> None: ...
    def kinetic_energy(self) -> float: ...
    def momentum(self) -> list: ...
    def elastic_energy(self) -> float: ...
    def contact_energy(self) -> float: ...
    def potential_energy(self) -> float: ...
    def neighbor_mean_stress(self) -> NDArray[np.float64]: ...
    def kernel_sum(self) -> NDArray[np.float64]: ...
    def deformation_gradients(self, displacements: NDArray[np.float64]) -> NDArray[np.float64]: ...
    def wall_forces(self) -> NDArray[np.float64]: ...
    def wall_impulses(self) -> NDArray[np.float64]: ...
    def diagnostics(self) -> dict: ...
