//! The master's static equilibrium by a sparse direct solve (faer LLᵀ): the quasi-static
//! scheme's master solve (docs/physics.md §5.8). The caller assembles K as triplets (the linear
//! elements, and in the coupled model every substructure's superelement S, §5.7); this module
//! owns what a static solve of the master needs beyond them: rigid plates as one unknown each
//! (§5.11), prescribed displacements moved to the right-hand side (§5.9), the free DOFs, the
//! factorisation, and the loads' reactions.
//!
//! [`super::solve`] keeps its matrix-free CG solve, the collapse compliance's, bit for bit as it
//! is (docs/decisions.md: its last bits feed the collapse test of the stored hashes).

use faer::linalg::solvers::Solve;
use faer::sparse::linalg::solvers::{Llt, SymbolicLlt};
use faer::sparse::{SparseColMat, Triplet};
use faer::{Mat, Side};

use super::master::Master;
use crate::{Error, Result};

/// D of K D = F on the master's free DOFs, and the loads' reactions R = Σ_p sign·(K D − F)_p.
///
/// `entries`: K as triplets (i, j, K_ij) over the master's DOFs, both triangles, repeats summed;
/// `f`: F; `prescribed`: the step whose prescribed displacements D_p are imposed (moved to the
/// right-hand side as − K_fp D_p), or None for D_p = 0. A rigid plate's DOFs map to their
/// representative, so that the system solved is Pᵀ K P with Pᵀ F. A DOF without stiffness on
/// its diagonal (below 1e-14 of the largest: nodes of replaced elements only) stays at 0.
/// Returns None if the system is not positive definite (a mechanism: the structure came apart)
/// or its solution is not finite.
pub fn direct_solve(
    master: &Master,
    entries: &[(usize, usize, f64)],
    f: &[f64],
    prescribed: Option<u64>,
) -> Result<Option<(Vec<f64>, Vec<f64>)>> {
    let nd = master.n_dofs();
    let rep = master.plate_representatives();
    let mut diag = vec![0.0; nd];
    for &(i, j, v) in entries {
        if rep[i] == rep[j] {
            diag[rep[i]] += v;
        }
    }
    let scale = diag.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let mut d = vec![0.0; nd];
    if let Some(n) = prescribed {
        for (dof, v) in master.prescribed_values(n) {
            d[dof] = v;
        }
    }
    let mut index = vec![usize::MAX; nd];
    let mut free = Vec::new();
    for i in 0..nd {
        if rep[i] == i && !master.is_fixed(i) && !master.is_prescribed(i) && diag[i] > 1e-14 * scale
        {
            index[i] = free.len();
            free.push(i);
        }
    }
    for i in 0..nd {
        index[i] = index[rep[i]];
    }
    let nf = free.len();
    if nf > 0 {
        let trip: Vec<Triplet<usize, usize, f64>> = entries
            .iter()
            .filter(|&&(i, j, _)| index[i] != usize::MAX && index[j] != usize::MAX)
            .filter(|&&(i, j, _)| index[i] >= index[j])
            .map(|&(i, j, v)| Triplet::new(index[i], index[j], v))
            .collect();
        let k = SparseColMat::<usize, f64>::try_new_from_triplets(nf, nf, &trip)
            .map_err(|e| Error::InvalidInput(format!("quasi-static master: assembly: {e:?}")))?;
        let Ok(symbolic) = SymbolicLlt::try_new(k.symbolic(), Side::Lower) else {
            return Ok(None);
        };
        let Ok(llt) = Llt::try_new_with_symbolic(symbolic, k.as_ref(), Side::Lower) else {
            return Ok(None);
        };
        let mut rhs = Mat::<f64>::zeros(nf, 1);
        for i in (0..nd).filter(|&i| index[i] != usize::MAX) {
            rhs[(index[i], 0)] += f[i];
        }
        // − K_fp D_p: the prescribed displacements as loads on the free DOFs.
        for &(i, j, v) in entries {
            if index[i] != usize::MAX && master.is_prescribed(j) {
                rhs[(index[i], 0)] -= v * d[j];
            }
        }
        llt.solve_in_place(rhs.as_mut());
        for i in (0..nd).filter(|&i| index[i] != usize::MAX) {
            d[i] = rhs[(index[i], 0)];
        }
        if d.iter().any(|v| !v.is_finite()) {
            return Ok(None);
        }
    }
    let mut residual = vec![0.0; nd];
    for &(i, j, v) in entries {
        if master.is_prescribed(i) {
            residual[i] += v * d[j];
        }
    }
    for (r, f) in residual.iter_mut().zip(f) {
        *r -= f;
    }
    let reactions = master.reactions_of(&residual);
    Ok(Some((d, reactions)))
}

/// The master's element stiffness of every active element that `skip` does not exclude, as
/// triplets over the master's DOFs (both triangles), in element order: the linear part of
/// [`direct_solve`]'s K.
pub fn element_triplets(master: &Master, skip: &[bool]) -> Vec<(usize, usize, f64)> {
    let mut entries = Vec::new();
    for e in 0..master.mesh().n_elements() {
        if !master.is_active(e) || skip[e] {
            continue;
        }
        let ke = master.element_stiffness(e);
        let dofs = master.dofs_of(e);
        for a in 0..8 {
            for b in 0..8 {
                entries.push((dofs[a], dofs[b], ke[a][b]));
            }
        }
    }
    entries
}
