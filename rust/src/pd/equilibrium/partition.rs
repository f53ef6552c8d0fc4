//! The partition of a body's particles (docs/physics.md §5.7): its bonds read as springs, free,
//! embedded, fixed and detached particles, the directions in which a particle hangs, and the
//! sparsity pattern of K_ff.

use faer::sparse::Triplet;

use crate::pd::body::PdBody;
use crate::pd::held::{HOLD_X, HOLD_Y};
use crate::pd::linear::Spring;
use crate::pd::params::Role;
use crate::{Error, Result};

/// Where a particle's two DOFs sit in the partition (docs/physics.md §5.3, §5.7).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DofClass {
    /// A free particle with at least one intact bond: unknowns 2r, 2r + 1 of K_ff.
    Free(usize),
    /// An embedded particle: rows 2r, 2r + 1 of the embedding basis.
    Embedded(usize),
    /// A fixed particle (its prescribed displacement enters the right-hand side of `solve`).
    Fixed,
    /// A free particle without an intact bond: not in the system.
    Detached,
}

/// A union–find over `0..n` (path halving; the smaller root of two becomes the root).
pub(super) struct UnionFind {
    parent: Vec<usize>,
}

impl UnionFind {
    pub(super) fn new(n: usize) -> Self {
        UnionFind {
            parent: (0..n).collect(),
        }
    }

    /// The root of `a`'s set.
    pub(super) fn root(&mut self, mut a: usize) -> usize {
        let parent = &mut self.parent;
        while parent[a] != a {
            parent[a] = parent[parent[a]];
            a = parent[a];
        }
        a
    }

    /// Join the sets of `a` and `b`.
    pub(super) fn union(&mut self, a: usize, b: usize) {
        let (ra, rb) = (self.root(a), self.root(b));
        if ra != rb {
            self.parent[ra.max(rb)] = ra.min(rb);
        }
    }
}

/// A body's bonds read and its particles partitioned ([`read_partition`]).
pub(super) struct Partition {
    /// The intact bonds (and the revived ones) as springs.
    pub(super) springs: Vec<Spring>,
    /// Per particle: whether it lost a bond (broken or pre-cut).
    pub(super) lost: Vec<bool>,
    /// The particle pairs of every bond, whatever its status.
    pub(super) pairs: Vec<(usize, usize)>,
    /// The partition of every particle, the particle of each free rank and of each embedded
    /// rank ([`partition`]).
    pub(super) class: Vec<DofClass>,
    pub(super) free: Vec<usize>,
    pub(super) embedded: Vec<usize>,
}

/// Read the body's bonds ([`read_bonds`], with `revived` ones counted as intact) and partition
/// its particles; an error if no free particle has an intact path to a prescribed one.
pub(super) fn read_partition(body: &PdBody, revived: &[Spring]) -> Result<Partition> {
    let (springs, lost, pairs) = read_bonds(body, revived)?;
    let (class, free, embedded) = partition(body.roles(), body.held(), &springs);
    if free.is_empty() {
        return Err(Error::Mechanism {
            step: 0,
            message: "equilibrium solver: the body has no free particle with an intact bond".into(),
        });
    }
    Ok(Partition {
        springs,
        lost,
        pairs,
        class,
        free,
        embedded,
    })
}

/// The partition (docs/physics.md §5.7): free ranks for the free particles that an intact path
/// of bonds ties to a prescribed (embedded or fixed) particle; embedded ranks; the rest. A free
/// particle without such a path (no bond left, or a fragment cut loose from every prescribed
/// particle) is *detached*: its equations are singular (any rigid motion solves them) and it
/// carries no force, so it leaves the system.
pub(super) fn partition(
    roles: &[Role],
    held: &[u8],
    springs: &[Spring],
) -> (Vec<DofClass>, Vec<usize>, Vec<usize>) {
    let np = roles.len();
    // Union–find over free particles joined by intact free–free bonds.
    let mut sets = UnionFind::new(np);
    for s in springs {
        if roles[s.i] == Role::Free && roles[s.j] == Role::Free {
            sets.union(s.i, s.j);
        }
    }
    let mut anchored = vec![false; np];
    // A particle with a held DOF is prescribed in that DOF: it anchors its fragment (§5.11).
    for p in 0..np {
        if roles[p] == Role::Free && held[p] != 0 {
            let r = sets.root(p);
            anchored[r] = true;
        }
    }
    for s in springs {
        for (p, q) in [(s.i, s.j), (s.j, s.i)] {
            if roles[p] == Role::Free && roles[q] != Role::Free {
                let r = sets.root(p);
                anchored[r] = true;
            }
        }
    }
    let (mut free, mut embedded) = (Vec::new(), Vec::new());
    let class = (0..np)
        .map(|p| match roles[p] {
            Role::Free if anchored[sets.root(p)] => {
                free.push(p);
                DofClass::Free(free.len() - 1)
            }
            Role::Free => DofClass::Detached,
            Role::Embedded => {
                embedded.push(p);
                DofClass::Embedded(embedded.len() - 1)
            }
            Role::Fixed => DofClass::Fixed,
        })
        .collect();
    (class, free, embedded)
}

/// Particles `p` whose own bonds leave a direction without stiffness (one bond, or collinear
/// ones: the 2×2 sum B = Σ k n nᵀ has λ_min ≤ 1e-8 λ_max): the unit null direction of each.
///
/// A particle with one held component hangs in the other if its bonds give that one no
/// stiffness; one with both held never hangs (docs/physics.md §5.11).
pub(super) fn hanging_directions(
    class: &[DofClass],
    held: &[u8],
    springs: &[Spring],
) -> Vec<(usize, [f64; 2])> {
    let mut b = vec![[0.0f64; 3]; class.len()];
    for s in springs {
        let bl = s.block();
        for p in [s.i, s.j] {
            b[p][0] += bl[0][0];
            b[p][1] += bl[0][1];
            b[p][2] += bl[1][1];
        }
    }
    let mut out = Vec::new();
    for (p, c) in class.iter().enumerate() {
        let DofClass::Free(r) = *c else { continue };
        let [a, o, d] = b[p];
        match held[p] {
            0 => {}
            HOLD_X | HOLD_Y => {
                // The unheld component's own stiffness.
                let (kf, dir) = if held[p] == HOLD_X {
                    (d, [0.0, 1.0])
                } else {
                    (a, [1.0, 0.0])
                };
                if kf <= 1e-8 * (a + d) {
                    out.push((r, dir));
                }
                continue;
            }
            _ => continue,
        }
        let (m, h) = (0.5 * (a + d), (0.25 * (a - d) * (a - d) + o * o).sqrt());
        let (lmax, lmin) = (m + h, m - h);
        if lmin <= 1e-8 * lmax {
            // Eigenvector of λ_min.
            let v = if o.abs() > 1e-300 {
                [lmin - d, o]
            } else if a <= d {
                [1.0, 0.0]
            } else {
                [0.0, 1.0]
            };
            let n = v[0].hypot(v[1]);
            out.push((r, [v[0] / n, v[1] / n]));
        }
    }
    out
}

/// [`read_bonds`]: the intact springs, whether each particle lost a bond, and the particle
/// pairs of every bond.
pub(super) type BondRead = (Vec<Spring>, Vec<bool>, Vec<(usize, usize)>);

/// The intact bonds of the body as springs (with `revived` ones counted as intact), per
/// particle whether it lost a bond (broken or pre-cut), and the particle pairs of every
/// bond whatever its status.
pub(super) fn read_bonds(body: &PdBody, revived: &[Spring]) -> Result<BondRead> {
    let lb = body.linear_bonds().map_err(|e| match e {
        Error::NoSymmetricLinearisation(_) => Error::NoSymmetricLinearisation(
            "equilibrium solver: bond_factor = \"paper\" has no symmetric linearisation".into(),
        ),
        e => e,
    })?;
    let key = |i: usize, j: usize| (i.min(j), i.max(j));
    let revived: std::collections::HashMap<(usize, usize), Spring> =
        revived.iter().map(|s| (key(s.i, s.j), *s)).collect();
    let mut weak = vec![false; body.n_particles()];
    let mut springs = Vec::with_capacity(lb.i.len());
    let mut all = Vec::with_capacity(lb.i.len());
    for b in 0..lb.i.len() {
        let (i, j) = (lb.i[b], lb.j[b]);
        all.push((i, j));
        if lb.status[b] == 1 && lb.stiffness[b] != 0.0 {
            springs.push(Spring {
                i,
                j,
                k: lb.stiffness[b],
                n: lb.direction[b],
                len: lb.length[b],
            });
        } else if let (3, Some(s)) = (lb.status[b], revived.get(&key(i, j))) {
            springs.push(*s);
        } else {
            weak[i] = true;
            weak[j] = true;
        }
    }
    Ok((springs, weak, all))
}

/// Free–free particle pairs (both free ranks) of the bonds `pairs`, sorted: the sparsity
/// pattern, a function of the partition alone (every bond, intact or not, is in it), so that
/// a solver rebuilt on restart from the same partition orders the factor the same way.
pub(super) fn free_pairs(class: &[DofClass], pairs: &[(usize, usize)]) -> Vec<(usize, usize)> {
    let mut p: Vec<(usize, usize)> = pairs
        .iter()
        .filter_map(|&(i, j)| match (class[i], class[j]) {
            (DofClass::Free(a), DofClass::Free(b)) => Some((a.min(b), a.max(b))),
            _ => None,
        })
        .collect();
    p.sort_unstable();
    p.dedup();
    p
}

/// Zero-valued lower-triangle entries of K_ff: every free particle's diagonal block and the
/// blocks of the pattern pairs.
pub(super) fn lower_pattern(
    nfree: usize,
    pattern: &[(usize, usize)],
) -> Vec<Triplet<usize, usize, f64>> {
    let mut t = Vec::with_capacity(3 * nfree + 4 * pattern.len());
    for r in 0..nfree {
        t.push(Triplet::new(2 * r, 2 * r, 0.0));
        t.push(Triplet::new(2 * r + 1, 2 * r, 0.0));
        t.push(Triplet::new(2 * r + 1, 2 * r + 1, 0.0));
    }
    for &(a, b) in pattern {
        // a < b: the block (b, a) is below the diagonal.
        for ra in 0..2 {
            for cb in 0..2 {
                t.push(Triplet::new(2 * b + ra, 2 * a + cb, 0.0));
            }
        }
    }
    t
}
