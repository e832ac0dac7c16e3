//! The `Simulation` object: scene set-up, stepping with the GIL released, inspection.

use crate::error::IntoPy;
use crate::material::{read_tensors, write_tensors, PyDruckerPrager};
use numpy::ndarray::{Array1, Array2, Array3};
use numpy::{
    IntoPyArray, PyArray1, PyArray2, PyArray3, PyReadonlyArray1, PyReadonlyArray2, PyReadonlyArray3,
};
use pyo3::exceptions::PyRuntimeError;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use sph_core::boundary::WallMotion;
use sph_core::material::ReturnBranch;
use sph_core::math::{Mat3, MatD, VecD};
use sph_core::simulation::{Config, InitialStress, Simulation};
use sph_core::symmetry::SymmetryPlane;
use sph_core::{Result, SphError};
use std::sync::{LockResult, Mutex, MutexGuard, TryLockError};

// The 3D simulation's fixed part is a few hundred bytes larger than the 2D one's (its
// buffers live on the heap); one lives in each Python object, so boxing would save
// nothing worth an indirection.
#[allow(clippy::large_enum_variant)]
enum Inner {
    D2(Simulation<2>),
    D3(Simulation<3>),
}

/// Runs `$body` with `$s` bound to the simulation of either dimension.
macro_rules! with_sim {
    ($self:expr, $s:ident => $body:expr) => {
        match $self {
            Inner::D2($s) => $body,
            Inner::D3($s) => $body,
        }
    };
}

fn read_points<const D: usize>(name: &str, a: &PyReadonlyArray2<'_, f64>) -> Result<Vec<VecD<D>>> {
    let view = a.as_array();
    if view.shape()[1] != D {
        return Err(SphError::InvalidInput(format!(
            "`{name}` must have shape (N, {D}) in {D}D, got {:?}",
            view.shape()
        )));
    }
    Ok((0..view.shape()[0])
        .map(|n| VecD::<D>::from_fn(|d, _| view[[n, d]]))
        .collect())
}

fn write_points<'py, const D: usize>(py: Python<'py>, v: &[VecD<D>]) -> Bound<'py, PyArray2<f64>> {
    Array2::from_shape_fn((v.len(), D), |(n, d)| v[n][d]).into_pyarray(py)
}

fn write_blocks<'py, const D: usize>(py: Python<'py>, m: &[MatD<D>]) -> Bound<'py, PyArray3<f64>> {
    Array3::from_shape_fn((m.len(), D, D), |(n, a, b)| m[n][(a, b)]).into_pyarray(py)
}

fn vector<const D: usize>(name: &'static str, v: &[f64]) -> Result<VecD<D>> {
    if v.len() != D {
        return Err(SphError::InvalidInput(format!(
            "`{name}` must have {D} components in {D}D, got {}",
            v.len()
        )));
    }
    Ok(VecD::<D>::from_column_slice(v))
}

struct Options {
    particle_spacing: f64,
    smoothing_length: Option<f64>,
    gravity: Option<Vec<f64>>,
    cfl: f64,
    dt: Option<f64>,
    allow_large_dt: bool,
    gradient_correction: bool,
    skin: f64,
    reorder: bool,
    domain: Option<(Vec<f64>, Vec<f64>)>,
    symmetry_planes: Vec<(usize, f64)>,
    artificial_viscosity: (f64, f64),
    gravity_ramp: f64,
    store_kernel_gradients: bool,
    wall_contact: f64,
    min_density_ratio: f64,
    threads: Option<usize>,
}

fn build<const D: usize>(o: Options) -> Result<Simulation<D>> {
    let mut c = Config::<D>::new(o.particle_spacing);
    if let Some(h) = o.smoothing_length {
        c.smoothing_length = h;
    }
    if let Some(g) = &o.gravity {
        c.gravity = vector::<D>("gravity", g)?;
    }
    c.cfl = o.cfl;
    c.dt = o.dt;
    c.allow_large_dt = o.allow_large_dt;
    c.gradient_correction = o.gradient_correction;
    c.skin_fraction = o.skin;
    c.reorder = o.reorder;
    if let Some((lo, hi)) = &o.domain {
        let (lo, hi) = (vector::<D>("domain", lo)?, vector::<D>("domain", hi)?);
        if (0..D).any(|d| hi[d] <= lo[d] || hi[d].is_nan() || lo[d].is_nan()) {
            return Err(SphError::InvalidInput(
                "`domain` must be (lower corner, upper corner) with upper > lower".into(),
            ));
        }
        c.domain = Some((lo, hi));
    }
    c.artificial_viscosity = o.artificial_viscosity;
    c.gravity_ramp = o.gravity_ramp;
    c.store_kernel_gradients = o.store_kernel_gradients;
    c.wall_contact = o.wall_contact;
    c.min_density_ratio = o.min_density_ratio;
    c.symmetry_planes = o
        .symmetry_planes
        .iter()
        .map(|&(axis, position)| SymmetryPlane { axis, position })
        .collect();
    Simulation::new(c, o.threads)
}

/// The compiled simulation; `granusph.Simulation` adds the documented Python API.
///
/// The state sits behind a lock, so that the object may be shared between Python
/// threads: a step runs with the GIL released, and a call from another thread while it
/// runs (a monitor reading `positions`, a second `step`) waits for it to finish, with
/// the GIL released, instead of failing on a borrow.
#[pyclass(name = "Simulation", module = "granusph._core", subclass, frozen)]
pub struct PySimulation {
    inner: Mutex<Inner>,
    dim: usize,
}

/// The state's lock as taken while the GIL was released (below).
struct Waited<'a>(LockResult<MutexGuard<'a, Inner>>);

// SAFETY: `Python::detach` runs its closure on the calling thread, so the guard is taken,
// used and released on that one thread; the bound only keeps values tied to the GIL out
// of the closure, and a guard is not one.
unsafe impl Send for Waited<'_> {}

impl PySimulation {
    /// The state, for the length of one call: at once if no other thread holds it,
    /// otherwise once the call that does has finished, waiting with the GIL released.
    /// (Waiting with the GIL held would deadlock: the stepping thread takes the GIL back
    /// before it lets the state go.) The waiting thread keeps the state it wakes with,
    /// which in practice keeps a thread stepping in a loop from starving it (the lock is
    /// not fair: the stepping thread may still take it first). A call never takes the
    /// state twice. A thread waiting here cannot be interrupted (Ctrl-C acts once it has
    /// the state).
    fn lock(&self, py: Python<'_>) -> PyResult<MutexGuard<'_, Inner>> {
        let taken = match self.inner.try_lock() {
            Ok(guard) => Ok(guard),
            Err(TryLockError::WouldBlock) => py.detach(|| Waited(self.inner.lock())).0,
            Err(TryLockError::Poisoned(e)) => Err(e),
        };
        // Only a panic inside the engine while it held the state poisons the lock; the
        // state may then be half updated.
        taken.map_err(|_| {
            PyRuntimeError::new_err(
                "an earlier call on this Simulation failed inside the engine and left its \
                 state unusable: set the scene up again",
            )
        })
    }
}

#[pymethods]
impl PySimulation {
    #[new]
    #[pyo3(signature = (dim=2, *, particle_spacing, smoothing_length=None, gravity=None, cfl=0.2, dt=None, allow_large_dt=false, gradient_correction=false, skin=0.1, reorder=true, domain=None, symmetry_planes=None, artificial_viscosity=(0.0, 0.0), gravity_ramp=0.0, store_kernel_gradients=false, wall_contact=0.0, min_density_ratio=0.0, threads=None))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        dim: i64,
        particle_spacing: f64,
        smoothing_length: Option<f64>,
        gravity: Option<Vec<f64>>,
        cfl: f64,
        dt: Option<f64>,
        allow_large_dt: bool,
        gradient_correction: bool,
        skin: f64,
        reorder: bool,
        domain: Option<(Vec<f64>, Vec<f64>)>,
        symmetry_planes: Option<Vec<(i64, f64)>>,
        artificial_viscosity: (f64, f64),
        gravity_ramp: f64,
        store_kernel_gradients: bool,
        wall_contact: f64,
        min_density_ratio: f64,
        threads: Option<i64>,
    ) -> PyResult<Self> {
        let threads = match threads {
            Some(t) if t < 1 || t > sph_core::simulation::MAX_THREADS as i64 => {
                return Err(SphError::InvalidParameter {
                    name: "threads",
                    value: t as f64,
                    allowed: "1 to 1024, or None for all cores",
                })
                .py()
            }
            t => t.map(|t| t as usize),
        };
        // The core's configuration calls it `skin_fraction`: named here as passed.
        if !(0.0..=1.0).contains(&skin) {
            return Err(SphError::InvalidParameter {
                name: "skin",
                value: skin,
                allowed: "in [0, 1] (a fraction of the kernel support)",
            })
            .py();
        }
        let mut planes = Vec::new();
        for (axis, position) in symmetry_planes.unwrap_or_default() {
            planes.push((
                crate::count("symmetry_planes axis", axis, "0 to dim - 1")?,
                position,
            ));
        }
        let o = Options {
            particle_spacing,
            smoothing_length,
            gravity,
            cfl,
            dt,
            allow_large_dt,
            gradient_correction,
            skin,
            reorder,
            domain,
            symmetry_planes: planes,
            artificial_viscosity,
            gravity_ramp,
            store_kernel_gradients,
            wall_contact,
            min_density_ratio,
            threads,
        };
        let inner = match dim {
            2 => Inner::D2(build::<2>(o).py()?),
            3 => Inner::D3(build::<3>(o).py()?),
            _ => {
                return Err(SphError::InvalidParameter {
                    name: "dim",
                    value: dim as f64,
                    allowed: "2 (plane strain) or 3",
                })
                .py()
            }
        };
        let dim = match inner {
            Inner::D2(_) => 2,
            Inner::D3(_) => 3,
        };
        Ok(Self {
            inner: Mutex::new(inner),
            dim,
        })
    }

    /// Spatial dimension (2 = plane strain, 3).
    #[getter]
    fn dim(&self) -> usize {
        self.dim
    }

    #[pyo3(signature = (positions, material, initial_stress="geostatic", stress=None))]
    fn _add_sediment(
        &self,
        py: Python<'_>,
        positions: PyReadonlyArray2<'_, f64>,
        material: PyRef<'_, PyDruckerPrager>,
        initial_stress: &str,
        stress: Option<PyReadonlyArray3<'_, f64>>,
    ) -> PyResult<usize> {
        let initial = match (initial_stress, &stress) {
            ("geostatic", None) => InitialStress::Geostatic,
            ("none", None) => InitialStress::None,
            ("prescribed", Some(a)) => InitialStress::Prescribed(read_tensors("initial_stress", a).py()?),
            (other, _) => {
                return Err(SphError::InvalidInput(format!(
                    "`initial_stress` must be \"geostatic\", \"none\" or an array of Cauchy stresses, got {other:?}"
                )))
                .py()
            }
        };
        let mat = material.inner;
        with_sim!(&mut *self.lock(py)?, s => {
            let pts = read_points("positions", &positions).py()?;
            s.add_sediment(&pts, mat, initial).py()
        })
    }

    #[pyo3(signature = (positions, times=None, displacements=None))]
    fn _add_wall(
        &self,
        py: Python<'_>,
        positions: PyReadonlyArray2<'_, f64>,
        times: Option<PyReadonlyArray1<'_, f64>>,
        displacements: Option<PyReadonlyArray2<'_, f64>>,
    ) -> PyResult<usize> {
        with_sim!(&mut *self.lock(py)?, s => {
            let pts = read_points("positions", &positions).py()?;
            let motion = match (&times, &displacements) {
                (Some(t), Some(u)) => WallMotion::piecewise_linear(
                    t.as_array().to_vec(),
                    read_points("motion displacements", u).py()?,
                )
                .py()?,
                (None, None) => WallMotion::fixed(),
                _ => return Err(SphError::InvalidInput(
                    "wall motion needs both times and displacements".into(),
                ))
                .py(),
            };
            s.add_wall(&pts, motion).py()
        })
    }

    /// Advance `n` steps with the GIL released.
    #[pyo3(signature = (n=1))]
    fn _step(&self, py: Python<'_>, n: i64) -> PyResult<()> {
        if n < 0 {
            return Err(SphError::InvalidParameter {
                name: "n",
                value: n as f64,
                allowed: ">= 0",
            })
            .py();
        }
        let mut guard = self.lock(py)?;
        let inner = &mut *guard;
        py.detach(move || with_sim!(inner, s => s.step(n as u64)))
            .py()
    }

    /// Validate the scene and compute the initial state without stepping.
    fn prepare(&self, py: Python<'_>) -> PyResult<()> {
        let mut guard = self.lock(py)?;
        let inner = &mut *guard;
        py.detach(move || with_sim!(inner, s => s.prepare())).py()
    }

    /// Simulated time (s).
    #[getter]
    fn time(&self, py: Python<'_>) -> PyResult<f64> {
        Ok(with_sim!(&*self.lock(py)?, s => s.time()))
    }
    /// Number of steps taken.
    #[getter]
    fn step_count(&self, py: Python<'_>) -> PyResult<u64> {
        Ok(with_sim!(&*self.lock(py)?, s => s.step_count()))
    }
    /// The time step (s): the requested one, or the CFL rule's.
    #[getter]
    fn dt(&self, py: Python<'_>) -> PyResult<f64> {
        with_sim!(&*self.lock(py)?, s => s.time_step()).py()
    }
    /// The CFL rule's time step alpha h / c_v (s).
    #[getter]
    fn cfl_time_step(&self, py: Python<'_>) -> PyResult<Option<f64>> {
        Ok(with_sim!(&*self.lock(py)?, s => s.cfl_time_step()))
    }
    /// Worker threads of this simulation's pool.
    #[getter]
    fn threads(&self, py: Python<'_>) -> PyResult<usize> {
        Ok(with_sim!(&*self.lock(py)?, s => s.threads()))
    }
    /// Initial particle spacing dx (m).
    #[getter]
    fn particle_spacing(&self, py: Python<'_>) -> PyResult<f64> {
        Ok(with_sim!(&*self.lock(py)?, s => s.config().particle_spacing))
    }
    /// Smoothing length h (m).
    #[getter]
    fn smoothing_length(&self, py: Python<'_>) -> PyResult<f64> {
        Ok(with_sim!(&*self.lock(py)?, s => s.config().smoothing_length))
    }
    /// Monaghan artificial viscosity (alpha, beta); (0, 0) is none.
    #[getter]
    fn artificial_viscosity(&self, py: Python<'_>) -> PyResult<(f64, f64)> {
        Ok(with_sim!(&*self.lock(py)?, s => s.config().artificial_viscosity))
    }
    /// Wall-contact stiffness kappa, a fraction of Young's modulus; 0 is none.
    #[getter]
    fn wall_contact(&self, py: Python<'_>) -> PyResult<f64> {
        Ok(with_sim!(&*self.lock(py)?, s => s.config().wall_contact))
    }
    /// The lowest density a particle may take, a fraction of rho_0; 0 is none.
    #[getter]
    fn min_density_ratio(&self, py: Python<'_>) -> PyResult<f64> {
        Ok(with_sim!(&*self.lock(py)?, s => s.config().min_density_ratio))
    }
    /// Mirror symmetry planes as (axis, position) pairs.
    #[getter]
    fn symmetry_planes(&self, py: Python<'_>) -> PyResult<Vec<(usize, f64)>> {
        Ok(
            with_sim!(&*self.lock(py)?, s => s.config().symmetry_planes.iter().map(|p| (p.axis, p.position)).collect()),
        )
    }
    /// Gravity (m/s^2).
    #[getter]
    fn gravity(&self, py: Python<'_>) -> PyResult<Vec<f64>> {
        Ok(with_sim!(&*self.lock(py)?, s => s.config().gravity.iter().copied().collect()))
    }
    /// Number of sediment particles.
    #[getter]
    fn n_sediment(&self, py: Python<'_>) -> PyResult<usize> {
        Ok(with_sim!(&*self.lock(py)?, s => s.sediment.len()))
    }
    /// Number of wall particles.
    #[getter]
    fn n_walls(&self, py: Python<'_>) -> PyResult<usize> {
        Ok(with_sim!(&*self.lock(py)?, s => s.walls.len()))
    }
    /// Sediment positions (N, dim) (m), a copy.
    #[getter]
    fn positions<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        Ok(
            with_sim!(&*self.lock(py)?, s => write_points(py, &s.in_insertion_order(&s.sediment.position))),
        )
    }
    /// Sediment velocities (N, dim) (m/s), a copy.
    #[getter]
    fn velocities<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        Ok(
            with_sim!(&*self.lock(py)?, s => write_points(py, &s.in_insertion_order(&s.sediment.velocity))),
        )
    }
    /// Sediment accelerations (N, dim) (m/s^2) of the last step, a copy.
    #[getter]
    fn accelerations<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        Ok(
            with_sim!(&*self.lock(py)?, s => write_points(py, &s.in_insertion_order(&s.sediment.acceleration))),
        )
    }
    /// Sediment densities (kg/m^3), a copy.
    #[getter]
    fn density<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray1<f64>>> {
        Ok(
            with_sim!(&*self.lock(py)?, s => s.in_insertion_order(&s.sediment.density).into_pyarray(py)),
        )
    }
    /// Sediment masses (kg; kg per metre of depth in 2D), a copy.
    #[getter]
    fn masses<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray1<f64>>> {
        Ok(
            with_sim!(&*self.lock(py)?, s => s.in_insertion_order(&s.sediment.mass).into_pyarray(py)),
        )
    }
    /// Cauchy stress (N, 3, 3) (Pa, tension-positive), a copy.
    #[getter]
    fn cauchy_stress<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray3<f64>>> {
        Ok(with_sim!(&*self.lock(py)?, s => write_tensors(py, &s.cauchy_stress())))
    }
    /// Kirchhoff stress (N, 3, 3) (Pa), a copy.
    #[getter]
    fn kirchhoff_stress<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray3<f64>>> {
        Ok(with_sim!(&*self.lock(py)?, s => {
            let tau: Vec<Mat3> = s
                .in_insertion_order(&s.sediment.kirchhoff_stress)
                .iter()
                .map(|t| t.to_mat3())
                .collect();
            write_tensors(py, &tau)
        }))
    }
    /// Whether each particle's last update ended on the yield surface (cone or apex).
    #[getter]
    fn plastic<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray1<bool>>> {
        Ok(
            with_sim!(&*self.lock(py)?, s => s.in_insertion_order(&s.sediment.branch).iter().map(|b| *b != ReturnBranch::Elastic).collect::<Array1<bool>>().into_pyarray(py)),
        )
    }
    /// Whether each particle's last update went through the apex (tension cut-off).
    #[getter]
    fn apex<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray1<bool>>> {
        Ok(
            with_sim!(&*self.lock(py)?, s => s.in_insertion_order(&s.sediment.branch).iter().map(|b| *b == ReturnBranch::Apex).collect::<Array1<bool>>().into_pyarray(py)),
        )
    }
    /// Wall positions (M, dim) (m), a copy.
    #[getter]
    fn wall_positions<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        Ok(with_sim!(&*self.lock(py)?, s => write_points(py, &s.walls.position)))
    }
    /// Wall stress (M, dim, dim): the first Piola–Kirchhoff stress extrapolated from the
    /// sediment (Pa); zero for wall particles out of contact.
    #[getter]
    fn wall_stress<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray3<f64>>> {
        Ok(with_sim!(&*self.lock(py)?, s => write_blocks(py, &s.walls.piola_stress)))
    }
    /// Wall group (the index returned by add_wall) of each wall particle.
    #[getter]
    fn wall_groups<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray1<u32>>> {
        Ok(with_sim!(&*self.lock(py)?, s => s.walls.group.clone().into_pyarray(py)))
    }

    /// Set the sediment velocities (N, dim) (m/s).
    fn _set_velocities(
        &self,
        py: Python<'_>,
        velocities: PyReadonlyArray2<'_, f64>,
    ) -> PyResult<()> {
        with_sim!(&mut *self.lock(py)?, s => {
            let v = read_points("velocities", &velocities).py()?;
            s.set_velocities(&v).py()
        })
    }
    /// Force (dim,) that each wall group exerts on the sediment at the last step
    /// (N; N/m in 2D), shape (groups, dim).
    fn wall_forces<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        Ok(with_sim!(&*self.lock(py)?, s => write_points(py, &s.wall_forces())))
    }
    /// Impulse (dim,) that each wall group has given the sediment over the steps taken
    /// (N s; N s/m in 2D), shape (groups, dim): the time integral of `wall_forces` as the
    /// steps applied them. With gravity's `M g t` it is the sediment's whole momentum
    /// change, to round-off, in a scene without symmetry planes.
    fn wall_impulses<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        Ok(with_sim!(&*self.lock(py)?, s => write_points(py, &s.wall_impulses())))
    }
    /// Kinetic energy of the sediment (J; J/m in 2D).
    fn kinetic_energy(&self, py: Python<'_>) -> PyResult<f64> {
        Ok(with_sim!(&*self.lock(py)?, s => s.kinetic_energy()))
    }
    /// Stored elastic (Hencky) energy of the sediment (J; J/m in 2D).
    fn elastic_energy(&self, py: Python<'_>) -> PyResult<f64> {
        Ok(with_sim!(&*self.lock(py)?, s => s.elastic_energy()))
    }
    /// Energy stored in the wall contact's springs (J; J/m in 2D); 0 without
    /// `wall_contact`.
    fn contact_energy(&self, py: Python<'_>) -> PyResult<f64> {
        with_sim!(&mut *self.lock(py)?, s => s.contact_energy()).py()
    }
    /// Gravitational potential energy -sum m g.x of the sediment (J; J/m in 2D).
    fn potential_energy(&self, py: Python<'_>) -> PyResult<f64> {
        Ok(with_sim!(&*self.lock(py)?, s => s.potential_energy()))
    }
    /// Shepard average of the neighbours' mean stress p = tr(sigma)/3 at each particle,
    /// itself excluded (Pa): compare with each particle's own p to see a checkerboard.
    fn neighbor_mean_stress<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let v = with_sim!(&mut *self.lock(py)?, s => s.neighbor_mean_stress()).py()?;
        Ok(v.into_pyarray(py))
    }
    /// Total momentum of the sediment (kg m/s; per metre in 2D).
    fn momentum(&self, py: Python<'_>) -> PyResult<Vec<f64>> {
        Ok(with_sim!(&*self.lock(py)?, s => s.momentum().iter().copied().collect()))
    }
    /// Sediment kernel sum sum_j V_j W_ij at each particle (1 inside the mass).
    fn kernel_sum<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let v = with_sim!(&mut *self.lock(py)?, s => s.kernel_sum()).py()?;
        Ok(v.into_pyarray(py))
    }
    /// Deformation gradients (N, 3, 3) that a sediment displacement field (N, dim) would
    /// produce at the current positions, walls held still (a diagnostic, not a step).
    fn deformation_gradients<'py>(
        &self,
        py: Python<'py>,
        displacements: PyReadonlyArray2<'py, f64>,
    ) -> PyResult<Bound<'py, PyArray3<f64>>> {
        let f = with_sim!(&mut *self.lock(py)?, s => {
            let du = read_points("displacements", &displacements).py()?;
            s.deformation_gradients(&du).py()?
        });
        Ok(write_tensors(py, &f))
    }
    /// Health counters, a dict: `step`, `time` (s), `apex_returns` (last step) and
    /// `apex_returns_total`, `plastic_particles`, `escaped`, `inside_walls`,
    /// `neighbor_builds`, `geostatic_returned`, `plane_reflections` and
    /// `kinetic_energy` (J; J/m in plane strain).
    fn diagnostics<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let (d, step, time, kinetic) = with_sim!(&*self.lock(py)?, s => {
            (s.diagnostics().clone(), s.step_count(), s.time(), s.kinetic_energy())
        });
        let out = PyDict::new(py);
        out.set_item("step", step)?;
        out.set_item("time", time)?;
        out.set_item("apex_returns", d.apex_returns)?;
        out.set_item("apex_returns_total", d.apex_returns_total)?;
        out.set_item("plastic_particles", d.plastic_particles)?;
        out.set_item("escaped", d.escaped)?;
        out.set_item("inside_walls", d.inside_walls)?;
        out.set_item("neighbor_builds", d.neighbor_builds)?;
        out.set_item("geostatic_returned", d.geostatic_returned)?;
        out.set_item("plane_reflections", d.plane_reflections)?;
        out.set_item("kinetic_energy", kinetic)?;
        Ok(out)
    }
}
