//! Automated mode selection from the stabilization diagram, in the spirit of
//! the automated-OMA systems of continuous bridge monitoring (Magalhaes,
//! Cunha & Caetano 2009): average-linkage hierarchical clustering of the
//! stable poles with the distance d = |f1 - f2| / max(f1, f2) + (1 - MAC),
//! cut at a height derived from the stability criteria themselves, then
//! clusters present in too few orders are dropped.

use super::{mac_complex, Pole, StabilizationDiagram};
use faer::c64;
use serde::ser::SerializeMap;
use serde::{Deserialize, Serialize};

/// Stability between consecutive orders. Defaults: 1 % frequency, 5 %
/// damping (relative), MAC >= 0.98, damping strictly inside (0, 20 %).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct StabilityCriteria {
    pub frequency_rel: f64,
    pub damping_rel: f64,
    pub mac_min: f64,
    pub damping_min: f64,
    pub damping_max: f64,
}

impl Default for StabilityCriteria {
    fn default() -> Self {
        StabilityCriteria {
            frequency_rel: 0.01,
            damping_rel: 0.05,
            mac_min: 0.98,
            damping_min: 0.0,
            damping_max: 0.20,
        }
    }
}

/// Clustering settings. Defaults need no tuning per site.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SelectionConfig {
    /// Dendrogram cut height; `None` = frequency_rel + (1 - mac_min) of the
    /// stability criteria (0.03 by default): two poles that would pass the
    /// stability test against each other are within it.
    pub cutoff: Option<f64>,
    /// A cluster must hold poles from at least this fraction of the orders.
    pub min_orders_fraction: f64,
    /// Report only modes that the other settings of `oma::reliability::variants`
    /// (more or fewer block rows, a lower highest order) find too.
    pub cross_check: bool,
}

impl Default for SelectionConfig {
    fn default() -> Self {
        SelectionConfig {
            cutoff: None,
            min_orders_fraction: 0.3,
            cross_check: true,
        }
    }
}

impl SelectionConfig {
    /// The cut height in use (see `cutoff`).
    pub fn cutoff_for(&self, crit: &StabilityCriteria) -> f64 {
        self.cutoff
            .unwrap_or(crit.frequency_rel + (1.0 - crit.mac_min))
    }
}

/// Real-ized mode shape keyed by channel id, in channel order.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Shape(pub Vec<(String, f64)>);

impl Shape {
    pub fn values(&self) -> Vec<f64> {
        self.0.iter().map(|(_, v)| *v).collect()
    }
    pub fn get(&self, channel: &str) -> Option<f64> {
        self.0.iter().find(|(c, _)| c == channel).map(|(_, v)| *v)
    }
}

impl Serialize for Shape {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let mut m = s.serialize_map(Some(self.0.len()))?;
        for (k, v) in &self.0 {
            m.serialize_entry(k, v)?;
        }
        m.end()
    }
}

impl<'de> Deserialize<'de> for Shape {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl<'de> serde::de::Visitor<'de> for V {
            type Value = Shape;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("a map from channel id to a number")
            }
            fn visit_map<A: serde::de::MapAccess<'de>>(self, mut a: A) -> Result<Shape, A::Error> {
                let mut v = Vec::new();
                while let Some((k, x)) = a.next_entry::<String, f64>()? {
                    v.push((k, x));
                }
                Ok(Shape(v))
            }
        }
        d.deserialize_map(V)
    }
}

/// One automatically selected physical mode.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Mode {
    /// Median over the cluster (one pole per order).
    pub frequency_hz: f64,
    /// Median over the cluster, fraction of critical.
    pub damping_ratio: f64,
    /// MAC with the same mode's previous shape; set by the tracker.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mac_to_previous: Option<f64>,
    /// Shape of the cluster pole nearest the median frequency, rotated to
    /// maximal real part, real part kept, largest component = +1.
    pub shape: Shape,
    /// Sample standard deviation across the cluster.
    pub frequency_std_hz: f64,
    pub damping_std: f64,
    /// Number of orders that contributed a pole.
    pub n_poles: usize,
    /// Modal phase collinearity of the chosen shape (1 = real mode).
    pub mpc: f64,
    /// Set by the tracker.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub track_id: Option<u64>,
    /// How well the record supports the mode; set by `run_oma`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reliability: Option<super::ModeReliability>,
}

/// Selects the physical modes from a diagram whose stability is marked.
pub fn select_modes(
    diagram: &StabilizationDiagram,
    crit: &super::StabilityCriteria,
    cfg: &SelectionConfig,
) -> Vec<Mode> {
    let stable: Vec<&Pole> = diagram
        .poles
        .iter()
        .flatten()
        .filter(|p| p.stable)
        .collect();
    if stable.is_empty() {
        return Vec::new();
    }
    let cutoff = cfg.cutoff_for(crit);
    let labels = average_linkage_clusters(&stable, cutoff);
    let n_clusters = labels.iter().copied().max().map_or(0, |m| m + 1);
    let min_orders = (cfg.min_orders_fraction * diagram.orders.len() as f64)
        .ceil()
        .max(2.0);

    let mut modes = Vec::new();
    for cl in 0..n_clusters {
        let members: Vec<&Pole> = stable
            .iter()
            .zip(&labels)
            .filter(|(_, &c)| c == cl)
            .map(|(p, _)| *p)
            .collect();
        let med_f = median(members.iter().map(|p| p.frequency_hz).collect());
        // A physical mode has one pole per order: keep the one nearest the median.
        let mut per_order: Vec<&Pole> = Vec::new();
        for p in &members {
            match per_order.iter_mut().find(|q| q.order == p.order) {
                Some(q) => {
                    if (p.frequency_hz - med_f).abs() < (q.frequency_hz - med_f).abs() {
                        *q = p;
                    }
                }
                None => per_order.push(p),
            }
        }
        if (per_order.len() as f64) < min_orders {
            continue;
        }
        let fs: Vec<f64> = per_order.iter().map(|p| p.frequency_hz).collect();
        let zs: Vec<f64> = per_order.iter().map(|p| p.damping_ratio).collect();
        let f = median(fs.clone());
        let z = median(zs.clone());
        let rep = per_order
            .iter()
            .min_by(|a, b| {
                (a.frequency_hz - f)
                    .abs()
                    .total_cmp(&(b.frequency_hz - f).abs())
            })
            .expect("non-empty cluster");
        let (real, mpc) = realize(&rep.shape);
        modes.push(Mode {
            frequency_hz: f,
            damping_ratio: z,
            mac_to_previous: None,
            shape: Shape(diagram.channels.iter().cloned().zip(real).collect()),
            frequency_std_hz: std_dev(&fs),
            damping_std: std_dev(&zs),
            n_poles: per_order.len(),
            mpc,
            track_id: None,
            reliability: None,
        });
    }
    modes.sort_by(|a, b| a.frequency_hz.total_cmp(&b.frequency_hz));
    modes
}

/// Rotates a complex shape by the angle that maximises the norm of its real
/// part (closed form: -arg(sum phi_k^2) / 2), keeps the real part and scales
/// the largest component to +1. Also returns the modal phase collinearity.
pub fn realize(shape: &[c64]) -> (Vec<f64>, f64) {
    let s2: c64 = shape.iter().map(|z| z * z).sum();
    let n2: f64 = shape.iter().map(|z| z.norm_sqr()).sum();
    let rot = c64::from_polar(1.0, -0.5 * s2.arg());
    let re: Vec<f64> = shape.iter().map(|z| (z * rot).re).collect();
    let big = re
        .iter()
        .copied()
        .fold(0.0f64, |m, v| if v.abs() > m.abs() { v } else { m });
    let real = if big == 0.0 {
        re
    } else {
        re.iter().map(|v| v / big).collect()
    };
    let mpc = if n2 > 0.0 {
        (s2.norm() / n2).powi(2)
    } else {
        0.0
    };
    (real, mpc)
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    let n = v.len();
    if n == 0 {
        f64::NAN
    } else if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

fn std_dev(v: &[f64]) -> f64 {
    if v.len() < 2 {
        return 0.0;
    }
    let m = v.iter().sum::<f64>() / v.len() as f64;
    (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (v.len() - 1) as f64).sqrt()
}

fn pole_distance(a: &Pole, b: &Pole) -> f64 {
    (a.frequency_hz - b.frequency_hz).abs() / a.frequency_hz.max(b.frequency_hz)
        + (1.0 - mac_complex(&a.shape, &b.shape))
}

/// Flat clusters of an average-linkage (UPGMA) dendrogram cut at `cutoff`.
/// Nearest-neighbour-chain algorithm, O(n^2) time and memory: average
/// linkage is reducible, so the merges it finds are those of the greedy
/// algorithm and the merges at height <= cutoff are exactly the cut.
fn average_linkage_clusters(poles: &[&Pole], cutoff: f64) -> Vec<usize> {
    let n = poles.len();
    let idx = |a: usize, b: usize| {
        if a < b {
            b * (b - 1) / 2 + a
        } else {
            a * (a - 1) / 2 + b
        }
    };
    let mut d = vec![0.0f64; n * (n.saturating_sub(1)) / 2];
    for b in 1..n {
        for a in 0..b {
            d[idx(a, b)] = pole_distance(poles[a], poles[b]);
        }
    }
    let mut size = vec![1usize; n];
    let mut active = vec![true; n];
    let mut parent: Vec<usize> = (0..n).collect();
    let mut chain: Vec<usize> = Vec::new();
    let mut remaining = n;
    while remaining > 1 {
        if chain.is_empty() {
            chain.push(active.iter().position(|&a| a).expect("an active cluster"));
        }
        let top = *chain.last().expect("non-empty chain");
        let prev = if chain.len() >= 2 {
            Some(chain[chain.len() - 2])
        } else {
            None
        };
        // Nearest active neighbour of top; ties go to the chain predecessor.
        let mut best = usize::MAX;
        let mut best_d = f64::INFINITY;
        for c in 0..n {
            if c == top || !active[c] {
                continue;
            }
            let dc = d[idx(top, c)];
            if dc < best_d || (dc == best_d && Some(c) == prev) {
                best_d = dc;
                best = c;
            }
        }
        if Some(best) == prev {
            chain.pop();
            chain.pop();
            let (a, b) = (top, best);
            if best_d <= cutoff {
                let (ra, rb) = (find(&mut parent, a), find(&mut parent, b));
                parent[ra] = rb;
            }
            // Lance-Williams update for average linkage; b is kept as the merged cluster.
            for c in 0..n {
                if active[c] && c != a && c != b {
                    let v = (size[a] as f64 * d[idx(a, c)] + size[b] as f64 * d[idx(b, c)])
                        / (size[a] + size[b]) as f64;
                    d[idx(b, c)] = v;
                }
            }
            size[b] += size[a];
            active[a] = false;
            remaining -= 1;
        } else {
            chain.push(best);
        }
    }
    // Relabel roots 0..k in order of first appearance.
    let mut label = vec![usize::MAX; n];
    let mut out = vec![0; n];
    let mut next = 0;
    for (p, o) in out.iter_mut().enumerate() {
        let r = find(&mut parent, p);
        if label[r] == usize::MAX {
            label[r] = next;
            next += 1;
        }
        *o = label[r];
    }
    out
}

fn find(parent: &mut [usize], mut x: usize) -> usize {
    while parent[x] != x {
        parent[x] = parent[parent[x]];
        x = parent[x];
    }
    x
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pole(order: usize, f: f64, shape: [f64; 2]) -> Pole {
        Pole {
            order,
            frequency_hz: f,
            damping_ratio: 0.01,
            shape: shape.iter().map(|&v| c64::new(v, 0.0)).collect(),
            stable_frequency: true,
            stable_damping: true,
            stable_shape: true,
            stable: true,
        }
    }

    /// Slow oracle: greedy agglomeration, recomputing average linkage from
    /// the member lists every time.
    fn greedy_average_linkage(poles: &[&Pole], cutoff: f64) -> Vec<Vec<usize>> {
        let mut cl: Vec<Vec<usize>> = (0..poles.len()).map(|p| vec![p]).collect();
        loop {
            let mut best = (f64::INFINITY, 0, 0);
            for a in 0..cl.len() {
                for b in a + 1..cl.len() {
                    let mut s = 0.0;
                    for &x in &cl[a] {
                        for &y in &cl[b] {
                            s += pole_distance(poles[x], poles[y]);
                        }
                    }
                    let v = s / (cl[a].len() * cl[b].len()) as f64;
                    if v < best.0 {
                        best = (v, a, b);
                    }
                }
            }
            if best.0 > cutoff || cl.len() < 2 {
                break;
            }
            let b = cl.remove(best.2);
            cl[best.1].extend(b);
        }
        for c in cl.iter_mut() {
            c.sort();
        }
        cl.sort();
        cl
    }

    #[test]
    fn nn_chain_matches_greedy_oracle() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let poles: Vec<Pole> = (0..60)
            .map(|k| {
                let f = [5.0, 5.1, 9.0][k % 3] * (1.0 + 0.02 * rng.random::<f64>());
                pole(k, f, [1.0, rng.random::<f64>()])
            })
            .collect();
        let refs: Vec<&Pole> = poles.iter().collect();
        for cutoff in [0.005, 0.02, 0.05, 0.3] {
            let labels = average_linkage_clusters(&refs, cutoff);
            let k = labels.iter().max().unwrap() + 1;
            let mut got: Vec<Vec<usize>> = (0..k)
                .map(|c| (0..refs.len()).filter(|&p| labels[p] == c).collect())
                .collect();
            got.sort();
            assert_eq!(
                got,
                greedy_average_linkage(&refs, cutoff),
                "cutoff {cutoff}"
            );
        }
    }

    #[test]
    fn realize_undoes_a_rotation_and_keeps_sign_convention() {
        let rot = c64::from_polar(2.0, 1.1);
        let z: Vec<c64> = [0.5, -1.0, 0.25]
            .iter()
            .map(|&v| c64::new(v, 0.0) * rot)
            .collect();
        let (r, mpc) = realize(&z);
        for (a, b) in r.iter().zip([-0.5, 1.0, -0.25]) {
            assert!((a - b).abs() < 1e-12, "{r:?}");
        }
        assert!((mpc - 1.0).abs() < 1e-12);
        let (_, mpc) = realize(&[c64::new(1.0, 0.0), c64::new(0.0, 1.0)]);
        assert!(mpc < 1e-12);
    }

    #[test]
    fn clusters_in_too_few_orders_are_dropped_and_modes_sorted() {
        let mut poles = Vec::new();
        for o in 1..=20 {
            poles.push(vec![pole(o, 9.0, [1.0, -1.0]), pole(o, 4.0, [1.0, 1.0])]);
        }
        poles[3].push(pole(4, 6.0, [1.0, 0.0]));
        let diagram = StabilizationDiagram {
            sample_rate_hz: 80.0,
            channels: vec!["a".into(), "b".into()],
            orders: (1..=20).collect(),
            poles,
            singular_values: vec![],
        };
        let modes = select_modes(
            &diagram,
            &StabilityCriteria::default(),
            &SelectionConfig::default(),
        );
        assert_eq!(modes.len(), 2);
        assert_eq!(modes[0].frequency_hz, 4.0);
        assert_eq!(modes[1].n_poles, 20);
        assert_eq!(
            modes[1].shape.0,
            vec![("a".into(), 1.0), ("b".into(), -1.0)]
        );
        let json = serde_json::to_value(&modes[1]).unwrap();
        assert_eq!(json["shape"]["b"], -1.0);
        assert!(json.get("mac_to_previous").is_none());
    }
}
