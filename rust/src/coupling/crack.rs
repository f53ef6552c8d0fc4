//! Through-crack detection (docs/design.md §4.3, the paper's "ultimate plastic load"): a connected zone
//! of cracked particles that joins two different free surfaces of the structure.
//!
//! Surfaces are labelled once per substructure: a free particle touches a surface when one of its
//! four grid neighbours is missing from the body. A missing neighbour outside the master mesh lies
//! beyond a boundary *side* (a maximal chain of collinear boundary edges: the beam's top, bottom,
//! ...); one inside the mesh was removed by a pre-crack, whose faces form one surface per notch.
//! Cracked particles are connected through their eight grid neighbours. To keep a crack at a
//! corner (one particle touching two sides) from counting, the two touching particles must be at
//! least `min_separation` apart (two horizons by default).

use std::collections::HashMap;

use crate::fe::mesh::Mesh;

/// Side label of each boundary edge of a mesh: edges that share a node and are collinear belong
/// to the same side.
#[derive(Debug, Clone)]
pub struct BoundarySides {
    /// Boundary edges (node pairs).
    pub edges: Vec<[usize; 2]>,
    /// Side id of each edge.
    pub side: Vec<usize>,
    /// Number of distinct sides.
    pub n_sides: usize,
}

fn find(parent: &mut [usize], mut i: usize) -> usize {
    while parent[i] != i {
        parent[i] = parent[parent[i]];
        i = parent[i];
    }
    i
}

impl BoundarySides {
    /// Group the boundary edges of `mesh` into straight sides.
    pub fn of(mesh: &Mesh) -> BoundarySides {
        let edges: Vec<[usize; 2]> = mesh.boundary_edges().into_iter().map(|(_, n)| n).collect();
        let nodes = mesh.nodes();
        let dir = |e: &[usize; 2]| {
            let a = nodes[e[0]];
            let b = nodes[e[1]];
            let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
            let l = (dx * dx + dy * dy).sqrt().max(f64::MIN_POSITIVE);
            [dx / l, dy / l]
        };
        let mut parent: Vec<usize> = (0..edges.len()).collect();
        let mut by_node: HashMap<usize, Vec<usize>> = HashMap::new();
        for (k, e) in edges.iter().enumerate() {
            by_node.entry(e[0]).or_default().push(k);
            by_node.entry(e[1]).or_default().push(k);
        }
        let mut keys: Vec<_> = by_node.keys().copied().collect();
        keys.sort_unstable();
        for n in keys {
            let list = &by_node[&n];
            for i in 0..list.len() {
                for j in i + 1..list.len() {
                    let (a, b) = (dir(&edges[list[i]]), dir(&edges[list[j]]));
                    if (a[0] * b[1] - a[1] * b[0]).abs() < 1e-6 {
                        let (ra, rb) = (find(&mut parent, list[i]), find(&mut parent, list[j]));
                        if ra != rb {
                            parent[ra.max(rb)] = ra.min(rb);
                        }
                    }
                }
            }
        }
        let mut id_of_root = HashMap::new();
        let mut side = Vec::with_capacity(edges.len());
        for k in 0..edges.len() {
            let r = find(&mut parent, k);
            let next = id_of_root.len();
            side.push(*id_of_root.entry(r).or_insert(next));
        }
        BoundarySides {
            n_sides: id_of_root.len(),
            edges,
            side,
        }
    }

    /// Side of the boundary edge nearest to `p`.
    pub fn nearest_side(&self, mesh: &Mesh, p: [f64; 2]) -> Option<usize> {
        let nodes = mesh.nodes();
        let mut best = (f64::INFINITY, None);
        for (k, e) in self.edges.iter().enumerate() {
            let d = segment_distance(p, nodes[e[0]], nodes[e[1]]);
            if d < best.0 {
                best = (d, Some(self.side[k]));
            }
        }
        best.1
    }
}

/// Distance from `p` to the segment `a`–`b`.
pub fn segment_distance(p: [f64; 2], a: [f64; 2], b: [f64; 2]) -> f64 {
    let (ex, ey) = (b[0] - a[0], b[1] - a[1]);
    let l2 = ex * ex + ey * ey;
    let t = if l2 > 0.0 {
        (((p[0] - a[0]) * ex + (p[1] - a[1]) * ey) / l2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let (dx, dy) = (p[0] - a[0] - t * ex, p[1] - a[1] - t * ey);
    (dx * dx + dy * dy).sqrt()
}

/// Surface labels of the particles of one PD body (CSR: particle -> labels).
#[derive(Debug, Clone, Default)]
pub struct SurfaceLabels {
    offsets: Vec<usize>,
    labels: Vec<u32>,
}

impl SurfaceLabels {
    /// Label every free particle that touches a surface.
    ///
    /// `keys` are the global grid indices, `free[i]` tells which particles may touch a surface,
    /// `centre(key)` gives a grid point's position, `notches` the pre-crack segments.
    pub fn build(
        keys: &[[i64; 2]],
        free: &[bool],
        centre: &dyn Fn([i64; 2]) -> [f64; 2],
        mesh: &Mesh,
        sides: &BoundarySides,
        notches: &[([f64; 2], [f64; 2])],
    ) -> SurfaceLabels {
        let present: std::collections::HashSet<[i64; 2]> = keys.iter().copied().collect();
        let mut offsets = Vec::with_capacity(keys.len() + 1);
        let mut labels = Vec::new();
        offsets.push(0);
        for (i, k) in keys.iter().enumerate() {
            if free[i] {
                let mut mine: Vec<u32> = Vec::new();
                for off in [[1, 0], [-1, 0], [0, 1], [0, -1]] {
                    let nk = [k[0] + off[0], k[1] + off[1]];
                    if present.contains(&nk) {
                        continue;
                    }
                    let p = centre(nk);
                    let label = if mesh.locate(p, 1e-9).is_some() {
                        // Inside the structure but absent: removed by a pre-crack.
                        let mut best = (f64::INFINITY, notches.len());
                        for (n, s) in notches.iter().enumerate() {
                            let d = segment_distance(p, s.0, s.1);
                            if d < best.0 {
                                best = (d, n);
                            }
                        }
                        sides.n_sides + best.1
                    } else {
                        match sides.nearest_side(mesh, p) {
                            Some(s) => s,
                            None => continue,
                        }
                    };
                    let label = label as u32;
                    if !mine.contains(&label) {
                        mine.push(label);
                    }
                }
                mine.sort_unstable();
                labels.extend(mine);
            }
            offsets.push(labels.len());
        }
        SurfaceLabels { offsets, labels }
    }

    /// Labels touched by particle `i`.
    pub fn of(&self, i: usize) -> &[u32] {
        &self.labels[self.offsets[i]..self.offsets[i + 1]]
    }
}

/// Whether a connected zone of `cracked` particles joins two different surfaces, with touching
/// particles at least `min_separation` apart.
pub fn through_crack(
    keys: &[[i64; 2]],
    positions: &[[f64; 2]],
    cracked: &[bool],
    labels: &SurfaceLabels,
    min_separation: f64,
) -> bool {
    let index: HashMap<[i64; 2], usize> = keys
        .iter()
        .enumerate()
        .filter(|(i, _)| cracked[*i])
        .map(|(i, k)| (*k, i))
        .collect();
    let mut seen = vec![false; keys.len()];
    let mut stack = Vec::new();
    let mut touching: Vec<(u32, usize)> = Vec::new();
    for start in 0..keys.len() {
        if !cracked[start] || seen[start] {
            continue;
        }
        touching.clear();
        seen[start] = true;
        stack.push(start);
        while let Some(i) = stack.pop() {
            for &l in labels.of(i) {
                touching.push((l, i));
            }
            let k = keys[i];
            for dx in -1..=1 {
                for dy in -1..=1 {
                    if let Some(&j) = index.get(&[k[0] + dx, k[1] + dy]) {
                        if !seen[j] {
                            seen[j] = true;
                            stack.push(j);
                        }
                    }
                }
            }
        }
        for a in 0..touching.len() {
            for b in a + 1..touching.len() {
                let (la, pa) = touching[a];
                let (lb, pb) = touching[b];
                if la != lb {
                    let (x, y) = (positions[pa], positions[pb]);
                    let d = ((x[0] - y[0]).powi(2) + (x[1] - y[1]).powi(2)).sqrt();
                    if d >= min_separation {
                        return true;
                    }
                }
            }
        }
    }
    false
}

#[cfg(test)]
mod tests {
    use super::*;

    fn beam() -> Mesh {
        Mesh::grid(&[0.0, 0.05, 0.1], &[0.0, 0.05, 0.1]).unwrap()
    }

    #[test]
    fn sides_of_a_rectangle_are_four() {
        let s = BoundarySides::of(&beam());
        assert_eq!(s.n_sides, 4);
        assert_eq!(s.edges.len(), 8);
    }

    fn block(nx: i64, ny: i64, dx: f64) -> (Vec<[i64; 2]>, Vec<[f64; 2]>) {
        let mut k = Vec::new();
        let mut x = Vec::new();
        for j in 0..ny {
            for i in 0..nx {
                k.push([i, j]);
                x.push([(i as f64 + 0.5) * dx, (j as f64 + 0.5) * dx]);
            }
        }
        (k, x)
    }

    #[test]
    fn vertical_crack_through_the_section_is_found_and_partial_one_is_not() {
        let mesh = beam();
        let sides = BoundarySides::of(&mesh);
        let dx = 0.002;
        let (keys, x) = block(50, 50, dx);
        let free = vec![true; keys.len()];
        let centre = |k: [i64; 2]| [(k[0] as f64 + 0.5) * dx, (k[1] as f64 + 0.5) * dx];
        let labels = SurfaceLabels::build(&keys, &free, &centre, &mesh, &sides, &[]);
        // Corner particle touches two sides, bulk particle none.
        assert_eq!(labels.of(0).len(), 2);
        assert_eq!(labels.of(51).len(), 0);
        let mut cracked = vec![false; keys.len()];
        for j in 10..50 {
            cracked[(j * 50 + 20) as usize] = true;
        }
        assert!(!through_crack(&keys, &x, &cracked, &labels, 0.012));
        for j in 0..10 {
            cracked[(j * 50 + 20 + (j % 2)) as usize] = true; // zig-zag, 8-connected
        }
        assert!(through_crack(&keys, &x, &cracked, &labels, 0.012));
        // A damaged corner alone is not a through crack.
        let mut corner = vec![false; keys.len()];
        corner[0] = true;
        corner[1] = true;
        corner[50] = true;
        assert!(!through_crack(&keys, &x, &corner, &labels, 0.012));
    }
}
