//! Master Q4 mesh: node coordinates, counter-clockwise connectivity, and the geometric queries the
//! coupling needs (boxes, point location, neighbours, boundary edges). docs/design.md §4.2.

// Small dense element math reads best with explicit indices; `!(x > 0.0)` is used on purpose
// so that NaN fails the check.
#![allow(clippy::needless_range_loop, clippy::neg_cmp_op_on_partial_ord)]

use std::collections::HashMap;

use super::q4::{self, Quad};
use crate::{Error, Result};

/// A validated quadrilateral mesh: every element is strictly convex and counter-clockwise.
#[derive(Debug, Clone)]
pub struct Mesh {
    nodes: Vec<[f64; 2]>,
    elements: Vec<[usize; 4]>,
    /// CSR node → elements that use it (sorted).
    node_elem_offsets: Vec<usize>,
    node_elem: Vec<usize>,
    /// Uniform bucket grid over element bounding boxes, for [`Mesh::locate`].
    grid: BucketGrid,
}

/// Uniform grid of buckets, each listing the elements whose (slightly enlarged) box touches it.
#[derive(Debug, Clone)]
struct BucketGrid {
    origin: [f64; 2],
    cell: [f64; 2],
    dims: [usize; 2],
    offsets: Vec<usize>,
    elems: Vec<usize>,
    /// Largest element extent, to turn a natural-coordinate tolerance into a distance.
    max_size: f64,
}

impl BucketGrid {
    fn build(nodes: &[[f64; 2]], elements: &[[usize; 4]]) -> BucketGrid {
        let mut bb = [f64::INFINITY, f64::INFINITY, -f64::INFINITY, -f64::INFINITY];
        let mut max_size: f64 = 0.0;
        let boxes: Vec<[f64; 4]> = elements
            .iter()
            .map(|el| {
                let b = q4::bbox(&el.map(|n| nodes[n]));
                max_size = max_size.max(b[2] - b[0]).max(b[3] - b[1]);
                bb[0] = bb[0].min(b[0]);
                bb[1] = bb[1].min(b[1]);
                bb[2] = bb[2].max(b[2]);
                bb[3] = bb[3].max(b[3]);
                b
            })
            .collect();
        let (w, h) = ((bb[2] - bb[0]).max(1e-300), (bb[3] - bb[1]).max(1e-300));
        let n = elements.len().max(1) as f64;
        let side = (w * h / n).sqrt();
        let nx = ((w / side).ceil() as usize).clamp(1, 4 * elements.len() + 1);
        let ny = ((h / side).ceil() as usize).clamp(1, 4 * elements.len() + 1);
        let cell = [w / nx as f64, h / ny as f64];
        let mut g = BucketGrid {
            origin: [bb[0], bb[1]],
            cell,
            dims: [nx, ny],
            offsets: vec![0; nx * ny + 1],
            elems: Vec::new(),
            max_size,
        };
        // Two passes: count, then fill (CSR), elements in increasing order within each bucket.
        let range = |g: &BucketGrid, b: &[f64; 4]| {
            let m = 1e-6 * (b[2] - b[0]).max(b[3] - b[1]);
            g.cells_of([b[0] - m, b[1] - m, b[2] + m, b[3] + m])
        };
        for b in &boxes {
            let (i0, j0, i1, j1) = range(&g, b);
            for j in j0..=j1 {
                for i in i0..=i1 {
                    g.offsets[j * nx + i + 1] += 1;
                }
            }
        }
        for k in 0..nx * ny {
            g.offsets[k + 1] += g.offsets[k];
        }
        let mut fill = g.offsets.clone();
        g.elems = vec![0; g.offsets[nx * ny]];
        for (e, b) in boxes.iter().enumerate() {
            let (i0, j0, i1, j1) = range(&g, b);
            for j in j0..=j1 {
                for i in i0..=i1 {
                    let c = j * nx + i;
                    g.elems[fill[c]] = e;
                    fill[c] += 1;
                }
            }
        }
        g
    }

    /// Inclusive cell index range (i0, j0, i1, j1) covering box b, clamped to the grid.
    fn cells_of(&self, b: [f64; 4]) -> (usize, usize, usize, usize) {
        let idx = |v: f64, k: usize| -> usize {
            let t = ((v - self.origin[k]) / self.cell[k]).floor();
            if t.is_nan() || t < 0.0 {
                0
            } else {
                (t as usize).min(self.dims[k] - 1)
            }
        };
        (idx(b[0], 0), idx(b[1], 1), idx(b[2], 0), idx(b[3], 1))
    }
}

/// Corner turn test tolerance: sin of the smallest accepted interior-angle deviation from 180°.
const CONVEX_TOL: f64 = 1e-10;

impl Mesh {
    /// Builds a mesh from node coordinates and 4-node connectivity.
    ///
    /// Validates finiteness and node indices. Clockwise elements are reordered to counter-clockwise
    /// (n1, n4, n3, n2). Elements with repeated nodes, zero area, collinear corners or a non-convex
    /// (or self-intersecting) outline are refused with [`Error::Mesh`] naming the element number, so
    /// that det J > 0 everywhere in every element (docs/physics.md §4.2).
    pub fn new(nodes: Vec<[f64; 2]>, mut elements: Vec<[usize; 4]>) -> Result<Mesh> {
        if nodes.is_empty() || elements.is_empty() {
            return Err(Error::Mesh(format!(
                "a mesh needs nodes and elements (got {} nodes, {} elements)",
                nodes.len(),
                elements.len()
            )));
        }
        if let Some((i, p)) = nodes
            .iter()
            .enumerate()
            .find(|(_, p)| !(p[0].is_finite() && p[1].is_finite()))
        {
            return Err(Error::Mesh(format!(
                "node {i} has non-finite coordinates {p:?}"
            )));
        }
        let nn = nodes.len();
        for (e, el) in elements.iter_mut().enumerate() {
            if let Some(&bad) = el.iter().find(|&&n| n >= nn) {
                return Err(Error::Mesh(format!(
                    "element {e} references node {bad}, but the mesh has {nn} nodes"
                )));
            }
            for a in 0..4 {
                for b in a + 1..4 {
                    if el[a] == el[b] {
                        return Err(Error::Mesh(format!(
                            "element {e} is degenerate: node {} appears twice in {el:?}",
                            el[a]
                        )));
                    }
                }
            }
            let q: Quad = el.map(|n| nodes[n]);
            let diag2 = {
                let b = q4::bbox(&q);
                (b[2] - b[0]).powi(2) + (b[3] - b[1]).powi(2)
            };
            let a = q4::area(&q);
            if !(a.abs() > 1e-12 * diag2) {
                return Err(Error::Mesh(format!(
                    "element {e} is degenerate: zero area (nodes {el:?})"
                )));
            }
            if a < 0.0 {
                *el = [el[0], el[3], el[2], el[1]];
            }
            let q: Quad = el.map(|n| nodes[n]);
            for c in 0..4 {
                let (p0, p1, p2) = (q[c], q[(c + 1) % 4], q[(c + 2) % 4]);
                let e1 = [p1[0] - p0[0], p1[1] - p0[1]];
                let e2 = [p2[0] - p1[0], p2[1] - p1[1]];
                let cross = e1[0] * e2[1] - e1[1] * e2[0];
                let scale = e1[0].hypot(e1[1]) * e2[0].hypot(e2[1]);
                if cross.abs() <= CONVEX_TOL * scale {
                    return Err(Error::Mesh(format!(
                        "element {e} is degenerate: collinear edges at node {} (nodes {el:?})",
                        el[(c + 1) % 4]
                    )));
                }
                if cross < 0.0 {
                    return Err(Error::Mesh(format!(
                        "element {e} is not convex (or self-intersecting) at node {} (nodes {el:?})",
                        el[(c + 1) % 4]
                    )));
                }
            }
        }
        // node → element adjacency (CSR)
        let mut node_elem_offsets = vec![0usize; nn + 1];
        for el in &elements {
            for &n in el {
                node_elem_offsets[n + 1] += 1;
            }
        }
        for i in 0..nn {
            node_elem_offsets[i + 1] += node_elem_offsets[i];
        }
        let mut fill = node_elem_offsets.clone();
        let mut node_elem = vec![0usize; node_elem_offsets[nn]];
        for (e, el) in elements.iter().enumerate() {
            for &n in el {
                node_elem[fill[n]] = e;
                fill[n] += 1;
            }
        }
        let grid = BucketGrid::build(&nodes, &elements);
        Ok(Mesh {
            nodes,
            elements,
            node_elem_offsets,
            node_elem,
            grid,
        })
    }

    /// Rectilinear mesh from grid lines x (length nx) and y (length ny), each strictly increasing,
    /// finite, with at least 2 entries (deck `[mesh] x, y`, docs/design.md §4.2).
    ///
    /// Node id = j·nx + i; element id = j·(nx−1) + i with nodes (i,j), (i+1,j), (i+1,j+1), (i,j+1).
    pub fn grid(x: &[f64], y: &[f64]) -> Result<Mesh> {
        for (name, v) in [("x", x), ("y", y)] {
            if v.len() < 2 {
                return Err(Error::Mesh(format!(
                    "mesh.{name} needs at least 2 grid lines, got {}",
                    v.len()
                )));
            }
            if let Some(i) = v.iter().position(|a| !a.is_finite()) {
                return Err(Error::Mesh(format!("mesh.{name}[{i}] is not finite")));
            }
            if let Some(i) = (1..v.len()).find(|&i| !(v[i] > v[i - 1])) {
                return Err(Error::Mesh(format!(
                    "mesh.{name} must be strictly increasing: {name}[{}] = {} is not above {name}[{}] = {}",
                    i,
                    v[i],
                    i - 1,
                    v[i - 1]
                )));
            }
        }
        let (nx, ny) = (x.len(), y.len());
        let mut nodes = Vec::with_capacity(nx * ny);
        for &yj in y {
            for &xi in x {
                nodes.push([xi, yj]);
            }
        }
        let mut elements = Vec::with_capacity((nx - 1) * (ny - 1));
        for j in 0..ny - 1 {
            for i in 0..nx - 1 {
                let n0 = j * nx + i;
                elements.push([n0, n0 + 1, n0 + nx + 1, n0 + nx]);
            }
        }
        Mesh::new(nodes, elements)
    }

    /// Node coordinates.
    pub fn nodes(&self) -> &[[f64; 2]] {
        &self.nodes
    }

    /// Element connectivity, counter-clockwise.
    pub fn elements(&self) -> &[[usize; 4]] {
        &self.elements
    }

    /// Number of nodes.
    pub fn n_nodes(&self) -> usize {
        self.nodes.len()
    }

    /// Number of elements.
    pub fn n_elements(&self) -> usize {
        self.elements.len()
    }

    /// Node coordinates of element e (panics if e ≥ n_elements: an internal index).
    pub fn quad(&self, e: usize) -> Quad {
        self.elements[e].map(|n| self.nodes[n])
    }

    /// Centroid of element e taken as x(ξ = 0), the mean of its nodes (exact for parallelograms).
    pub fn centroid(&self, e: usize) -> [f64; 2] {
        q4::map(&self.quad(e), [0.0, 0.0])
    }

    /// [xmin, ymin, xmax, ymax] over all nodes.
    pub fn bounding_box(&self) -> [f64; 4] {
        let mut b = [f64::INFINITY, f64::INFINITY, -f64::INFINITY, -f64::INFINITY];
        for p in &self.nodes {
            b[0] = b[0].min(p[0]);
            b[1] = b[1].min(p[1]);
            b[2] = b[2].max(p[0]);
            b[3] = b[3].max(p[1]);
        }
        b
    }

    /// Nodes with xmin − tol ≤ x ≤ xmax + tol and ymin − tol ≤ y ≤ ymax + tol, b = [xmin, ymin,
    /// xmax, ymax] (inclusive boxes of supports and loads, docs/design.md §4.2), in increasing order.
    pub fn nodes_in_box(&self, b: [f64; 4], tol: f64) -> Vec<usize> {
        (0..self.nodes.len())
            .filter(|&i| in_box(self.nodes[i], b, tol))
            .collect()
    }

    /// Elements whose centroid lies in the inclusive box b (± tol), e.g. `[[substructure]] box`.
    pub fn elements_in_box(&self, b: [f64; 4], tol: f64) -> Vec<usize> {
        (0..self.elements.len())
            .filter(|&e| in_box(self.centroid(e), b, tol))
            .collect()
    }

    /// The lowest-numbered element containing p (|ξ|, |η| ≤ 1 + tol) and p's natural coordinates
    /// there (docs/physics.md §4.4: on a shared edge all candidates interpolate alike).
    pub fn locate(&self, p: [f64; 2], tol: f64) -> Option<(usize, [f64; 2])> {
        if !(p[0].is_finite() && p[1].is_finite()) {
            return None;
        }
        let g = &self.grid;
        let r = tol.max(0.0) * g.max_size;
        let (i0, j0, i1, j1) = g.cells_of([p[0] - r, p[1] - r, p[0] + r, p[1] + r]);
        let mut cand: Vec<usize> = Vec::new();
        for j in j0..=j1 {
            for i in i0..=i1 {
                let c = j * g.dims[0] + i;
                cand.extend_from_slice(&g.elems[g.offsets[c]..g.offsets[c + 1]]);
            }
        }
        cand.sort_unstable();
        cand.dedup();
        cand.into_iter()
            .find_map(|e| q4::locate(&self.quad(e), p, tol).map(|xi| (e, xi)))
    }

    /// Elements sharing at least one node with e, sorted, without e (empty if e is out of range).
    pub fn node_neighbours(&self, e: usize) -> Vec<usize> {
        let Some(el) = self.elements.get(e) else {
            return Vec::new();
        };
        let mut out: Vec<usize> = el
            .iter()
            .flat_map(|&n| {
                self.node_elem[self.node_elem_offsets[n]..self.node_elem_offsets[n + 1]]
                    .iter()
                    .copied()
            })
            .filter(|&f| f != e)
            .collect();
        out.sort_unstable();
        out.dedup();
        out
    }

    /// Elements using node n, sorted (empty if n is out of range).
    pub fn elements_of_node(&self, n: usize) -> &[usize] {
        if n >= self.nodes.len() {
            return &[];
        }
        &self.node_elem[self.node_elem_offsets[n]..self.node_elem_offsets[n + 1]]
    }

    /// Edges used by exactly one element: (element, [a, b]) with a → b in the element's
    /// counter-clockwise order (so the outward normal is (dy, −dx)); ordered by element, then edge.
    pub fn boundary_edges(&self) -> Vec<(usize, [usize; 2])> {
        let key = |a: usize, b: usize| if a < b { (a, b) } else { (b, a) };
        let mut count: HashMap<(usize, usize), u32> =
            HashMap::with_capacity(4 * self.elements.len());
        for el in &self.elements {
            for k in 0..4 {
                *count.entry(key(el[k], el[(k + 1) % 4])).or_insert(0) += 1;
            }
        }
        let mut out = Vec::new();
        for (e, el) in self.elements.iter().enumerate() {
            for k in 0..4 {
                let (a, b) = (el[k], el[(k + 1) % 4]);
                if count[&key(a, b)] == 1 {
                    out.push((e, [a, b]));
                }
            }
        }
        out
    }
}

fn in_box(p: [f64; 2], b: [f64; 4], tol: f64) -> bool {
    p[0] >= b[0] - tol && p[0] <= b[2] + tol && p[1] >= b[1] - tol && p[1] <= b[3] + tol
}

#[cfg(test)]
mod tests {
    use super::*;

    fn unit_square_nodes() -> Vec<[f64; 2]> {
        vec![[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]]
    }

    #[test]
    fn clockwise_quad_is_reordered() {
        let m = Mesh::new(unit_square_nodes(), vec![[0, 3, 2, 1]]).unwrap();
        assert_eq!(m.elements()[0], [0, 1, 2, 3]);
        assert!(q4::area(&m.quad(0)) > 0.0);
    }

    #[test]
    fn degenerate_elements_are_refused_by_number() {
        let mut nodes = unit_square_nodes();
        nodes.push([2.0, 0.0]);
        nodes.push([3.0, 0.0]);
        nodes.push([0.6, 0.4]);
        let good = [0, 1, 2, 3];
        // repeated node
        let err = Mesh::new(nodes.clone(), vec![good, [1, 4, 4, 2]]).unwrap_err();
        assert!(
            matches!(&err, Error::Mesh(m) if m.contains("element 1")),
            "{err}"
        );
        // three collinear corners (a triangle in disguise)
        let err = Mesh::new(nodes.clone(), vec![good, good, [1, 4, 5, 2]]).unwrap_err();
        assert!(
            matches!(&err, Error::Mesh(m) if m.contains("element 2")),
            "{err}"
        );
        // zero area: all collinear
        let mut n2 = nodes.clone();
        n2.push([4.0, 0.0]);
        let err = Mesh::new(n2, vec![[1, 4, 5, 7]]).unwrap_err();
        assert!(
            matches!(&err, Error::Mesh(m) if m.contains("element 0")),
            "{err}"
        );
        // non-convex (arrowhead: node 6 below the diagonal)
        let err = Mesh::new(nodes.clone(), vec![good, [0, 1, 2, 6]]).unwrap_err();
        assert!(matches!(&err, Error::Mesh(m) if m.contains("element 1") && m.contains("convex")));
        // self-intersecting bow tie
        let err = Mesh::new(nodes.clone(), vec![[0, 2, 1, 3]]).unwrap_err();
        assert!(
            matches!(&err, Error::Mesh(m) if m.contains("element 0")),
            "{err}"
        );
        // bad index, non-finite node, empty
        assert!(matches!(
            Mesh::new(nodes.clone(), vec![[0, 1, 2, 9]]),
            Err(Error::Mesh(_))
        ));
        let mut n3 = nodes.clone();
        n3[2] = [f64::NAN, 1.0];
        assert!(matches!(Mesh::new(n3, vec![good]), Err(Error::Mesh(_))));
        assert!(Mesh::new(nodes, vec![]).is_err());
    }

    #[test]
    fn grid_numbering_and_refusals() {
        let m = Mesh::grid(&[0.0, 0.1, 0.15], &[0.0, 0.05, 0.1]).unwrap();
        assert_eq!(m.n_nodes(), 9);
        assert_eq!(m.n_elements(), 4);
        assert_eq!(m.nodes()[3 + 2], [0.15, 0.05]); // j = 1, i = 2
        assert_eq!(m.elements()[1], [1, 2, 5, 4]);
        assert_eq!(m.bounding_box(), [0.0, 0.0, 0.15, 0.1]);
        assert!(Mesh::grid(&[0.0, 0.1, 0.1], &[0.0, 1.0]).is_err());
        assert!(Mesh::grid(&[0.0, 0.2, 0.1], &[0.0, 1.0]).is_err());
        assert!(Mesh::grid(&[0.0], &[0.0, 1.0]).is_err());
        assert!(Mesh::grid(&[0.0, f64::INFINITY], &[0.0, 1.0]).is_err());
        assert!(Mesh::grid(&[0.0, 1.0], &[f64::NAN, 1.0]).is_err());
    }

    #[test]
    fn boxes_neighbours_boundary() {
        // 4 × 3 elements on [0,4] × [0,3]
        let m = Mesh::grid(&[0.0, 1.0, 2.0, 3.0, 4.0], &[0.0, 1.0, 2.0, 3.0]).unwrap();
        assert_eq!(
            m.nodes_in_box([0.0, 0.0, 0.0, 3.0], 1e-9),
            vec![0, 5, 10, 15]
        );
        assert_eq!(
            m.nodes_in_box([4.0, 1.5, 4.0, 1.5], 1e-9),
            Vec::<usize>::new()
        );
        assert_eq!(m.nodes_in_box([4.0, 1.0, 4.0, 1.0], 1e-9), vec![9]);
        assert_eq!(m.elements_in_box([0.0, 0.0, 1.0, 3.0], 1e-9), vec![0, 4, 8]);
        assert_eq!(m.centroid(5), [1.5, 1.5]);
        assert_eq!(m.node_neighbours(5), vec![0, 1, 2, 4, 6, 8, 9, 10]);
        assert_eq!(m.node_neighbours(0), vec![1, 4, 5]);
        assert!(m.node_neighbours(99).is_empty());
        let be = m.boundary_edges();
        assert_eq!(be.len(), 2 * (4 + 3));
        // bottom edge of element 0 runs left to right (ccw), the left edge downwards
        assert!(be.contains(&(0, [0, 1])));
        assert!(be.contains(&(0, [5, 0])));
        // every boundary edge has its outward normal pointing out of the box
        for (e, [a, b]) in be {
            let (pa, pb) = (m.nodes()[a], m.nodes()[b]);
            let nrm = [pb[1] - pa[1], -(pb[0] - pa[0])];
            let c = m.centroid(e);
            let mid = [(pa[0] + pb[0]) / 2.0, (pa[1] + pb[1]) / 2.0];
            assert!(nrm[0] * (mid[0] - c[0]) + nrm[1] * (mid[1] - c[1]) > 0.0);
        }
    }

    #[test]
    fn locate_points_first_element_on_shared_edges() {
        let m = Mesh::grid(&[0.0, 0.1, 0.15, 0.2], &[0.0, 0.05, 0.1]).unwrap();
        let (e, xi) = m.locate([0.101, 0.083], 1e-9).unwrap();
        assert_eq!(e, 4);
        assert!((xi[0] - (2.0 * 0.101 - 0.25) / 0.05).abs() < 1e-12);
        // shared vertical edge x = 0.1 between elements 0 and 1: first one wins
        let (e, xi) = m.locate([0.1, 0.02], 1e-9).unwrap();
        assert_eq!(e, 0);
        assert!((xi[0] - 1.0).abs() < 1e-12);
        assert!(m.locate([0.25, 0.02], 1e-9).is_none());
        assert!(m.locate([0.2 + 1e-12, 0.02], 1e-9).is_some());
        assert!(m.locate([f64::NAN, 0.02], 1e-9).is_none());
        // every grid point of a fine lattice is found in the element a brute-force scan finds
        for i in 0..=40 {
            for j in 0..=20 {
                let p = [0.2 * i as f64 / 40.0, 0.1 * j as f64 / 20.0];
                let brute = (0..m.n_elements())
                    .find_map(|e| q4::locate(&m.quad(e), p, 1e-9).map(|xi| (e, xi)));
                assert_eq!(m.locate(p, 1e-9), brute);
            }
        }
    }
}
