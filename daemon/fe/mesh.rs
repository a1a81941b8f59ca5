//! The deck model's topology: nodes, elements and the equation numbering,
//! built once from a [`StructureSpec`] (no material values here).
//!
//! Geometry: x along the span from the pinned support line, y across (0 on
//! the centre line), z up from the stringers' centroid. Along x, stations
//! at the deck ends, the support lines, every crossbeam, and
//! `elements_per_bay` divisions of each bay between them. At every
//! station: one deck node per deck line (the stringer lines and
//! `deck_elements_between_stringers` divisions between them) in the
//! panels' mid-plane, and one node per stringer on its centroidal axis.
//! The stringer nodes carry the stringers (Timoshenko beams), the
//! crossbeams (beams across, from the stringer axes, optionally offset in
//! height) and, at the support lines, the concrete blocks (beams across);
//! connectors tie each stringer node, through a rigid link up to the deck
//! plane, to the deck node above it.
//!
//! Supports: bearing points at the blocks' underside, under the chosen
//! stringer lines. Their conditions (pinned: u_x = u_y = u_z = 0 there;
//! roller: u_y = u_z = 0) act through the rigid offset from the block axis,
//! so they are eliminated as slave DOFs of the node (u_x = h theta_y,
//! u_y = -h theta_x) rather than approximated by penalty springs.
//!
//! Equations are numbered station by station, so the matrices are banded
//! with about two stations' worth of DOFs on either side of the diagonal.

use super::beam::local_axes;
use super::spec::StructureSpec;
use super::FeError;

/// What a physical DOF is in the equations.
#[derive(Debug, Clone, PartialEq)]
pub enum Dof {
    Free(usize),
    Fixed,
    /// A combination of free DOFs: (physical dof index, coefficient).
    Slave(Vec<(usize, f64)>),
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub enum NodeKind {
    Deck { line: usize },
    Stringer { index: usize },
    Crossbeam,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Node {
    pub pos: [f64; 3],
    pub kind: NodeKind,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Member {
    Stringer(usize),
    Crossbeam,
    Block,
}

#[derive(Debug, Clone, PartialEq)]
pub struct BeamElem {
    pub nodes: [usize; 2],
    pub member: Member,
    pub length: f64,
    pub axes: [[f64; 3]; 3],
    pub offsets: [[f64; 3]; 2],
}

#[derive(Debug, Clone, PartialEq)]
pub struct PlateElem {
    /// Counter-clockwise from (x_i, y_k).
    pub nodes: [usize; 4],
    pub a: f64,
    pub b: f64,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Connector {
    pub stringer_node: usize,
    pub deck_node: usize,
    /// Rigid link from the stringer axis up to the deck plane.
    pub offset: [f64; 3],
    /// Length of stringer the connector stands for (m).
    pub length: f64,
    pub stringer: usize,
}

#[derive(Debug, Clone, PartialEq)]
pub struct PostMass {
    pub node: usize,
    pub offset: [f64; 3],
}

/// Expanded equation map of one element DOF: (equation, coefficient).
pub type EqMap = Vec<(usize, f64)>;

#[derive(Debug, Clone)]
pub struct Mesh {
    pub nodes: Vec<Node>,
    pub beams: Vec<BeamElem>,
    pub plates: Vec<PlateElem>,
    pub connectors: Vec<Connector>,
    pub posts: Vec<PostMass>,
    /// x of every station.
    pub stations: Vec<f64>,
    /// y of every deck line.
    pub lines: Vec<f64>,
    /// deck_node[station][line].
    pub deck_node: Vec<Vec<usize>>,
    /// stringer_node[station][stringer].
    pub stringer_node: Vec<Vec<usize>>,
    /// Height of the deck mid-plane above the stringers' centroid (m).
    pub deck_z: f64,
    /// Block mass spread over the stringer lines it spans.
    pub block_mass_factor: f64,
    pub dofs: Vec<Dof>,
    pub n_eq: usize,
    pub bandwidth: usize,
    /// Physical u_z DOFs of the bearings when they are springs
    /// ([`crate::fe::spec::SupportSpec::vertical_stiffness_n_per_m`]).
    pub bearings: Vec<usize>,
}

fn subdivide(a: f64, b: f64, n: usize, out: &mut Vec<f64>) {
    for k in 0..n {
        out.push(a + (b - a) * k as f64 / n as f64);
    }
}

impl Mesh {
    pub fn build(spec: &StructureSpec) -> Result<Mesh, FeError> {
        let bad = |m: String| Err(FeError::Spec(m));
        let l = spec.span_m;
        let mesh = &spec.mesh;
        if mesh.elements_per_bay == 0 || mesh.deck_elements_between_stringers == 0 {
            return bad("mesh divisions must be >= 1".into());
        }
        if spec.stringers.len() < 2 {
            return bad("at least two stringers are needed".into());
        }
        let mut ys: Vec<f64> = spec.stringers.iter().map(|s| s.y_m).collect();
        let mut order: Vec<usize> = (0..ys.len()).collect();
        order.sort_by(|&a, &b| ys[a].total_cmp(&ys[b]));
        if order != (0..ys.len()).collect::<Vec<_>>() {
            return bad("stringers must be listed from the smallest y to the largest".into());
        }
        ys.dedup_by(|a, b| (*a - *b).abs() < 1e-9);
        if ys.len() != spec.stringers.len() {
            return bad("two stringers on the same line".into());
        }
        // Stations.
        let mut keys = vec![-spec.overhang_m, 0.0, l, l + spec.overhang_m];
        for &x in &spec.crossbeams.positions_m {
            if !(x > 0.0 && x < l) {
                return bad(format!("crossbeam at {x} m is not inside the span"));
            }
            keys.push(x);
        }
        keys.sort_by(f64::total_cmp);
        keys.dedup_by(|a, b| (*a - *b).abs() < 1e-9);
        let bay = spec
            .crossbeams
            .positions_m
            .windows(2)
            .map(|w| w[1] - w[0])
            .fold(f64::INFINITY, f64::min)
            .min(l);
        let h_typ = bay / mesh.elements_per_bay as f64;
        let mut stations = Vec::new();
        for w in keys.windows(2) {
            let inside = w[0] >= -1e-12 && w[1] <= l + 1e-12;
            let n = if inside {
                mesh.elements_per_bay
            } else {
                ((w[1] - w[0]) / h_typ).ceil().max(1.0) as usize
            };
            subdivide(w[0], w[1], n, &mut stations);
        }
        stations.push(*keys.last().unwrap_or(&l));
        // Deck lines.
        let mut lines = Vec::new();
        for w in ys.windows(2) {
            subdivide(w[0], w[1], mesh.deck_elements_between_stringers, &mut lines);
        }
        lines.push(*ys.last().unwrap_or(&0.0));
        let top = spec
            .stringers
            .iter()
            .map(|s| {
                0.5 * s.profile.h_mm * 1e-3
                    + s.strips.as_ref().map_or(0.0, |t| t.thickness_mm * 1e-3)
            })
            .fold(0.0f64, f64::max);
        let deck_z = top + 0.5 * spec.deck.depth_m;
        let is_cb = |x: f64| {
            spec.crossbeams
                .positions_m
                .iter()
                .any(|&c| (c - x).abs() < 1e-9)
        };
        let zc = spec.crossbeams.z_offset_m;
        let ncb = spec.mesh.crossbeam_elements.max(1);
        let mut nodes = Vec::new();
        let mut deck_node: Vec<Vec<usize>> = Vec::new();
        let mut stringer_node: Vec<Vec<usize>> = Vec::new();
        let mut beams = Vec::new();
        let mut cb_nodes: Vec<Vec<usize>> = Vec::new();
        for &x in &stations {
            deck_node.push(
                lines
                    .iter()
                    .enumerate()
                    .map(|(k, &y)| {
                        nodes.push(Node {
                            pos: [x, y, deck_z],
                            kind: NodeKind::Deck { line: k },
                        });
                        nodes.len() - 1
                    })
                    .collect(),
            );
            stringer_node.push(
                ys.iter()
                    .enumerate()
                    .map(|(s, &y)| {
                        nodes.push(Node {
                            pos: [x, y, 0.0],
                            kind: NodeKind::Stringer { index: s },
                        });
                        nodes.len() - 1
                    })
                    .collect::<Vec<_>>(),
            );
            let mut inner = Vec::new();
            if is_cb(x) {
                for w in ys.windows(2) {
                    for k in 1..ncb {
                        let y = w[0] + (w[1] - w[0]) * k as f64 / ncb as f64;
                        nodes.push(Node {
                            pos: [x, y, zc],
                            kind: NodeKind::Crossbeam,
                        });
                        inner.push(nodes.len() - 1);
                    }
                }
            }
            cb_nodes.push(inner);
        }
        let along_x = local_axes([1.0, 0.0, 0.0], [0.0, 0.0, 1.0]);
        let along_y = local_axes([0.0, 1.0, 0.0], [0.0, 0.0, 1.0]);
        let ns = stations.len();
        for i in 0..ns - 1 {
            for (s, (&a, &b)) in stringer_node[i]
                .iter()
                .zip(&stringer_node[i + 1])
                .enumerate()
            {
                beams.push(BeamElem {
                    nodes: [a, b],
                    member: Member::Stringer(s),
                    length: stations[i + 1] - stations[i],
                    axes: along_x,
                    offsets: [[0.0; 3]; 2],
                });
            }
        }
        for (i, &x) in stations.iter().enumerate() {
            if is_cb(x) {
                let mut k = 0;
                for s in 0..ys.len() - 1 {
                    let mut chain = vec![(stringer_node[i][s], true)];
                    for _ in 1..ncb {
                        chain.push((cb_nodes[i][k], false));
                        k += 1;
                    }
                    chain.push((stringer_node[i][s + 1], true));
                    for w in chain.windows(2) {
                        let off = |at_stringer: bool| {
                            if at_stringer {
                                [0.0, 0.0, zc]
                            } else {
                                [0.0; 3]
                            }
                        };
                        beams.push(BeamElem {
                            nodes: [w[0].0, w[1].0],
                            member: Member::Crossbeam,
                            length: (ys[s + 1] - ys[s]) / ncb as f64,
                            axes: along_y,
                            offsets: [off(w[0].1), off(w[1].1)],
                        });
                    }
                }
            }
            let support = x.abs() < 1e-9 || (x - l).abs() < 1e-9;
            if support {
                for s in 0..ys.len() - 1 {
                    beams.push(BeamElem {
                        nodes: [stringer_node[i][s], stringer_node[i][s + 1]],
                        member: Member::Block,
                        length: ys[s + 1] - ys[s],
                        axes: along_y,
                        offsets: [[0.0; 3]; 2],
                    });
                }
            }
        }
        let mut plates = Vec::new();
        for i in 0..ns - 1 {
            for k in 0..lines.len() - 1 {
                plates.push(PlateElem {
                    nodes: [
                        deck_node[i][k],
                        deck_node[i + 1][k],
                        deck_node[i + 1][k + 1],
                        deck_node[i][k + 1],
                    ],
                    a: stations[i + 1] - stations[i],
                    b: lines[k + 1] - lines[k],
                });
            }
        }
        let mut connectors = Vec::new();
        for (i, _) in stations.iter().enumerate() {
            let left = if i > 0 {
                stations[i] - stations[i - 1]
            } else {
                0.0
            };
            let right = if i + 1 < ns {
                stations[i + 1] - stations[i]
            } else {
                0.0
            };
            for (s, &y) in ys.iter().enumerate() {
                let k = lines
                    .iter()
                    .position(|&v| (v - y).abs() < 1e-9)
                    .ok_or_else(|| FeError::Spec("stringer off every deck line".into()))?;
                connectors.push(Connector {
                    stringer_node: stringer_node[i][s],
                    deck_node: deck_node[i][k],
                    offset: [0.0, 0.0, deck_z],
                    length: 0.5 * (left + right),
                    stringer: s,
                });
            }
        }
        let mut posts = Vec::new();
        let p = &spec.posts;
        let zp = -p.bottom_below_centroid_m + 0.5 * p.length_m;
        for (i, &x) in stations.iter().enumerate() {
            if !is_cb(x) {
                continue;
            }
            for (s, sign) in [(0usize, -1.0), (ys.len() - 1, 1.0)] {
                posts.push(PostMass {
                    node: stringer_node[i][s],
                    offset: [0.0, sign * p.outside_web_m, zp],
                });
            }
        }
        let spread = ys[ys.len() - 1] - ys[0];
        let block_mass_factor = (spec.end_blocks.width_m / spread).max(1.0);
        let mut dofs = vec![Dof::Fixed; 0];
        for n in &nodes {
            for c in 0..6 {
                // The panels have no drilling stiffness and nothing else
                // acts on a deck node's rotation about z.
                let fixed = matches!(n.kind, NodeKind::Deck { .. }) && c == 5;
                dofs.push(if fixed { Dof::Fixed } else { Dof::Free(0) });
            }
        }
        // Bearings: pinned at x = 0, roller at x = L, through the offset
        // h from the block axis down to its underside.
        let h = 0.5 * spec.end_blocks.height_m;
        let mut bearings = Vec::new();
        for (x, pinned) in [(0.0, true), (l, false)] {
            let i = stations
                .iter()
                .position(|&v| (v - x).abs() < 1e-9)
                .ok_or_else(|| FeError::Spec("no station on a support line".into()))?;
            for &y in &spec.supports.y_m {
                let s = ys
                    .iter()
                    .position(|&v| (v - y).abs() < 1e-9)
                    .ok_or_else(|| {
                        FeError::Spec(format!("bearing at y = {y} m is not under a stringer"))
                    })?;
                let n = stringer_node[i][s];
                let d = |c: usize| 6 * n + c;
                if pinned {
                    dofs[d(0)] = Dof::Slave(vec![(d(4), h)]);
                }
                dofs[d(1)] = Dof::Slave(vec![(d(3), -h)]);
                if spec.supports.vertical_stiffness_n_per_m.is_some() {
                    bearings.push(d(2));
                } else {
                    dofs[d(2)] = Dof::Fixed;
                }
            }
        }
        let mut n_eq = 0;
        for d in dofs.iter_mut() {
            if let Dof::Free(e) = d {
                *e = n_eq;
                n_eq += 1;
            }
        }
        let mut mesh = Mesh {
            nodes,
            beams,
            plates,
            connectors,
            posts,
            stations,
            lines,
            deck_node,
            stringer_node,
            deck_z,
            block_mass_factor,
            dofs,
            n_eq,
            bandwidth: 0,
            bearings,
        };
        mesh.bandwidth = mesh.compute_bandwidth();
        Ok(mesh)
    }

    /// The equations a physical DOF stands for.
    pub fn eq_map(&self, phys: usize) -> EqMap {
        match &self.dofs[phys] {
            Dof::Free(e) => vec![(*e, 1.0)],
            Dof::Fixed => Vec::new(),
            Dof::Slave(terms) => terms
                .iter()
                .filter_map(|&(p, c)| match self.dofs[p] {
                    Dof::Free(e) => Some((e, c)),
                    _ => None,
                })
                .collect(),
        }
    }

    /// Physical DOF values from an equation vector.
    pub fn physical(&self, x: &[f64]) -> Vec<f64> {
        (0..self.dofs.len())
            .map(|p| self.eq_map(p).iter().map(|&(e, c)| c * x[e]).sum())
            .collect()
    }

    /// Physical DOF indices of every element: beams, plates (5 per node:
    /// no drilling), connectors, posts, in that order.
    pub fn element_dofs(&self) -> Vec<Vec<usize>> {
        let six = |n: usize| (0..6).map(move |c| 6 * n + c);
        let mut out = Vec::new();
        for b in &self.beams {
            out.push(six(b.nodes[0]).chain(six(b.nodes[1])).collect());
        }
        for p in &self.plates {
            out.push(
                p.nodes
                    .iter()
                    .flat_map(|&n| (0..5).map(move |c| 6 * n + c))
                    .collect(),
            );
        }
        for c in &self.connectors {
            out.push(six(c.stringer_node).chain(six(c.deck_node)).collect());
        }
        for p in &self.posts {
            out.push(six(p.node).collect());
        }
        out
    }

    fn compute_bandwidth(&self) -> usize {
        let mut bw = 0;
        for dofs in self.element_dofs() {
            let eqs: Vec<usize> = dofs
                .iter()
                .flat_map(|&p| self.eq_map(p).into_iter().map(|(e, _)| e))
                .collect();
            if let (Some(lo), Some(hi)) = (eqs.iter().min(), eqs.iter().max()) {
                bw = bw.max(hi - lo);
            }
        }
        bw
    }

    /// The station interval and the fraction within it for x, clamped to
    /// the deck.
    pub fn locate_x(&self, x: f64) -> (usize, f64) {
        locate(&self.stations, x)
    }

    pub fn locate_y(&self, y: f64) -> (usize, f64) {
        locate(&self.lines, y)
    }
}

fn locate(grid: &[f64], v: f64) -> (usize, f64) {
    let n = grid.len();
    let v = v.clamp(grid[0], grid[n - 1]);
    let i = grid.windows(2).position(|w| v <= w[1]).unwrap_or(n - 2);
    (i, (v - grid[i]) / (grid[i + 1] - grid[i]))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reference_mesh_has_stations_at_supports_crossbeams_and_midspan() {
        let spec = StructureSpec::reference();
        let m = Mesh::build(&spec).unwrap();
        // -0.15, 0, 0.625, 1.25, ... 8.45, 9.075, 9.7, 9.85: 19 stations.
        assert_eq!(m.stations.len(), 19);
        assert!(m.stations.iter().any(|&x| (x - 4.85).abs() < 1e-9));
        assert_eq!(m.lines.len(), 5);
        // 14 posts, 7 crossbeams x 2 halves, 2 blocks x 2 halves.
        assert_eq!(m.posts.len(), 14);
        let count = |k: Member| m.beams.iter().filter(|b| b.member == k).count();
        assert_eq!(count(Member::Crossbeam), 14);
        assert_eq!(count(Member::Block), 4);
        assert_eq!(count(Member::Stringer(1)), 18);
        // Band: about two stations of (5 deck x 6 + 3 stringers x 6) DOFs.
        assert!(m.bandwidth < 2 * 48, "{}", m.bandwidth);
        // Pinned: 2 x (u_x, u_y slaves + u_z fixed); roller: 2 x (u_y, u_z);
        // deck drilling fixed at every deck node.
        let deck_nodes = 19 * 5;
        assert_eq!(m.n_eq, m.nodes.len() * 6 - deck_nodes - 10);
    }
}
