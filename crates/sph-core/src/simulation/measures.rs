//! Measures of the state: energies, momentum, stresses and kernel sums.

use super::*;

impl<const D: usize> Simulation<D> {
    /// Stored elastic (Hencky) energy `sum V_0 (K eps_v^2 / 2 + mu |dev eps|^2)` of the
    /// sediment, from the principal logarithmic elastic strains of `be` (J; J/m in 2D).
    pub fn elastic_energy(&self) -> Real {
        let s = &self.sediment;
        let plane_strain = D == 2;
        self.pool
            .install(|| {
                (0..s.len())
                    .into_par_iter()
                    .map(|i| {
                        let mat = &self.materials[s.material[i] as usize];
                        let be = &s.elastic_left_cauchy_green[i].to_mat3();
                        let spec = if plane_strain {
                            crate::material::eigen::plane_strain(be)
                        } else {
                            crate::material::eigen::general(be)
                        };
                        let eps = spec.values.map(|l| 0.5 * l.max(Real::MIN_POSITIVE).ln());
                        let ev = eps.sum();
                        let dev2: Real = eps.iter().map(|e| (e - ev / 3.0).powi(2)).sum();
                        let v0 = s.mass[i] / s.reference_density[i];
                        v0 * (0.5 * mat.bulk_modulus() * ev * ev + mat.shear_modulus() * dev2)
                    })
                    .collect::<Vec<Real>>()
            })
            .iter()
            .sum()
    }

    /// Gravitational potential energy `-sum m g . x` of the sediment (J; J/m in 2D),
    /// relative to the origin.
    pub fn potential_energy(&self) -> Real {
        let g = self.config.gravity;
        self.sediment
            .position
            .iter()
            .zip(&self.sediment.mass)
            .map(|(x, m)| -m * g.dot(x))
            .sum()
    }

    /// Shepard average `sum_j V_j W_ij p_j / sum_j V_j W_ij` of the mean stress
    /// `p = tr(sigma)/3` around each sediment particle, itself excluded (Pa): the
    /// neighbourhood value against which a checkerboard stress field shows. In insertion
    /// order.
    pub fn neighbor_mean_stress(&mut self) -> Result<Vec<Real>> {
        self.prepare()?;
        let s = &self.sediment;
        let p: Vec<Real> = (0..s.len())
            .map(|i| s.kirchhoff_stress[i].trace() / 3.0 * s.density[i] / s.reference_density[i])
            .collect();
        let stored: Vec<Real> = self.pool.install(|| {
            (0..s.len())
                .into_par_iter()
                .map(|i| {
                    let (mut num, mut den) = (0.0, 0.0);
                    self.for_each_kernel_weight(i, |j, w| {
                        num += w * p[j];
                        den += w;
                    });
                    if den > 0.0 {
                        num / den
                    } else {
                        p[i]
                    }
                })
                .collect()
        });
        Ok(self.in_insertion_order(&stored))
    }

    /// Kinetic energy `sum m |v|^2 / 2` of the sediment (J; J/m in plane strain).
    pub fn kinetic_energy(&self) -> Real {
        self.sediment
            .velocity
            .iter()
            .zip(&self.sediment.mass)
            .map(|(v, m)| 0.5 * m * v.norm_squared())
            .sum()
    }

    /// Cauchy stress `sigma = tau rho / rho_0` of each sediment particle (Pa), in
    /// insertion order.
    pub fn cauchy_stress(&self) -> Vec<Mat3> {
        let s = &self.sediment;
        self.slot
            .iter()
            .map(|&k| {
                let i = k as usize;
                s.kirchhoff_stress[i].to_mat3() * (s.density[i] / s.reference_density[i])
            })
            .collect()
    }

    /// Sediment kernel sum `sum_j V_j W_ij` (self included) at each sediment particle:
    /// 1 inside the mass, less near a free surface (the deposit criterion of physics.md).
    /// In insertion order.
    pub fn kernel_sum(&mut self) -> Result<Vec<Real>> {
        self.prepare()?;
        let stored = self.pool.install(|| self.stored_kernel_sums());
        Ok(self.in_insertion_order(&stored))
    }

    /// [`Self::kernel_sum`] in storage order, on the pool the caller runs in.
    pub(super) fn stored_kernel_sums(&self) -> Vec<Real> {
        let s = &self.sediment;
        let w0 = self.kernel.value(0.0);
        (0..s.len())
            .into_par_iter()
            .map(|i| {
                let mut sum = s.volume(i) * w0;
                self.for_each_kernel_weight(i, |_, w| sum += w);
                sum
            })
            .collect()
    }

    /// Calls `visit(j, V_j W_ij)` for the sediment neighbours of `i` and their images
    /// (itself excluded), at the current positions and densities.
    pub(super) fn for_each_kernel_weight(&self, i: usize, mut visit: impl FnMut(usize, Real)) {
        let s = &self.sediment;
        let k = &self.kernel;
        let xi = s.position[i];
        for &j in self.neighbors.sediment_sediment.of(i) {
            let j = j as usize;
            visit(j, s.volume(j) * k.value((s.position[j] - xi).norm()));
        }
        for (image, list) in self.images.iter().zip(&self.neighbors.sediment_image) {
            for &j in list.of(i) {
                let j = j as usize;
                visit(
                    j,
                    s.volume(j) * k.value((image.point(&s.position[j]) - xi).norm()),
                );
            }
        }
    }

    /// Total momentum `sum m v` of the sediment.
    pub fn momentum(&self) -> VecD<D> {
        self.sediment
            .velocity
            .iter()
            .zip(&self.sediment.mass)
            .map(|(v, m)| v * *m)
            .sum()
    }
}
