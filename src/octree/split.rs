//! Space split into k-d domains balanced by particle count: the ranks of a
//! sort-last render (`mpirun`, src/app/ranks.rs), and the chunks of a set
//! too large for one device's storage-buffer bindings, each with its own
//! octree (tc renders them one after another as ray segments).
//!
//! Each split halves the domains and cuts the part's particles in that
//! proportion along the longest axis of their extent. The domains are
//! half-open boxes `lo <= x < hi` that tile the supports' padded box, so a
//! sample belongs to exactly one; a domain's members are the particles whose
//! support reaches it (its own and the ghosts beside it), so every sample it
//! holds sees every particle that reaches it.

use crate::data::camera::CameraBasis;
use crate::data::particles::ParticleSet;

/// A node of the k-d tree: a rank's domain, or a split plane.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
enum KdNode {
    Leaf(usize),
    Split {
        axis: usize,
        plane: f32,
        below: usize,
        above: usize,
    },
}

/// The domains: half-open boxes `lo <= x < hi` that tile the
/// particles' support box, one per rank or chunk, with their k-d tree.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Decomposition {
    /// Per rank, its domain's corners (lo, hi).
    pub domains: Vec<([f32; 3], [f32; 3])>,
    nodes: Vec<KdNode>,
}

impl Decomposition {
    /// Splits `set` among `ranks` ranks, balanced by count: each split halves
    /// the ranks and cuts the part's particles in that proportion along the
    /// longest axis of their extent. The outer faces are the supports' box,
    /// padded so that every sample a support reaches lies inside.
    pub fn new(set: &ParticleSet, ranks: usize) -> Decomposition {
        let ranks = ranks.max(1);
        let (lo, hi) = if set.is_empty() {
            ([0.0; 3], [1.0; 3])
        } else {
            set.support_bounds()
        };
        let pad = (0..3).map(|a| hi[a] - lo[a]).fold(0f32, f32::max) * 1e-3 + 1e-6;
        let lo = lo.map(|v| v - pad);
        let hi = hi.map(|v| v + pad);
        let mut d = Decomposition {
            domains: vec![(lo, hi); ranks],
            nodes: Vec::new(),
        };
        let mut order: Vec<usize> = (0..set.len()).collect();
        d.split(&set.positions, &mut order, 0, ranks, lo, hi);
        d
    }

    fn split(
        &mut self,
        positions: &[[f32; 3]],
        part: &mut [usize],
        first: usize,
        ranks: usize,
        lo: [f32; 3],
        hi: [f32; 3],
    ) -> usize {
        let at = self.nodes.len();
        if ranks == 1 {
            self.domains[first] = (lo, hi);
            self.nodes.push(KdNode::Leaf(first));
            return at;
        }
        // The longest axis of the part's extent (of its box where it is empty).
        let extent = |a: usize| {
            let (mut l, mut h) = (f32::INFINITY, f32::NEG_INFINITY);
            for &i in part.iter() {
                l = l.min(positions[i][a]);
                h = h.max(positions[i][a]);
            }
            if l <= h {
                h - l
            } else {
                hi[a] - lo[a]
            }
        };
        let axis = (0..3)
            .max_by(|&a, &b| extent(a).total_cmp(&extent(b)))
            .unwrap_or(0);
        part.sort_by(|&a, &b| positions[a][axis].total_cmp(&positions[b][axis]));
        let below_ranks = ranks / 2;
        let k = part.len() * below_ranks / ranks;
        let plane = if part.is_empty() {
            0.5 * (lo[axis] + hi[axis])
        } else if k < part.len() {
            positions[part[k]][axis]
        } else {
            hi[axis]
        }
        .clamp(lo[axis], hi[axis]);
        let cut = part.partition_point(|&i| positions[i][axis] < plane);
        self.nodes.push(KdNode::Leaf(usize::MAX)); // replaced below
        let (mut below_hi, mut above_lo) = (hi, lo);
        below_hi[axis] = plane;
        above_lo[axis] = plane;
        let (below_part, above_part) = part.split_at_mut(cut);
        let below = self.split(positions, below_part, first, below_ranks, lo, below_hi);
        let above = self.split(
            positions,
            above_part,
            first + below_ranks,
            ranks - below_ranks,
            above_lo,
            hi,
        );
        self.nodes[at] = KdNode::Split {
            axis,
            plane,
            below,
            above,
        };
        at
    }

    /// The rank whose domain holds `x` (outside the tiled box: the nearest
    /// domain along each split).
    pub fn owner(&self, x: [f32; 3]) -> usize {
        let mut at = 0;
        for _ in 0..self.nodes.len() {
            match self.nodes[at] {
                KdNode::Leaf(rank) => return rank,
                KdNode::Split {
                    axis,
                    plane,
                    below,
                    above,
                } => at = if x[axis] < plane { below } else { above },
            }
        }
        0
    }

    /// The particles (indices into `set`) whose support reaches rank
    /// `rank`'s domain: its own, and the ghosts beside it.
    pub fn members(&self, set: &ParticleSet, rank: usize) -> Vec<usize> {
        let (lo, hi) = self.domains[rank];
        (0..set.len())
            .filter(|&i| {
                let p = set.positions[i];
                let d2: f32 = (0..3)
                    .map(|a| (lo[a] - p[a]).max(p[a] - hi[a]).max(0.0).powi(2))
                    .sum();
                let h = set.support[i];
                d2 < h * h
            })
            .collect()
    }

    /// Chunk `chunk`'s members as a set of their own, with every field of
    /// `set`, and `field` at them: what one chunk's octree is built from.
    pub fn chunk(&self, set: &ParticleSet, field: &[f32], chunk: usize) -> (ParticleSet, Vec<f32>) {
        let members = self.members(set, chunk);
        let names: Vec<&str> = set.fields.iter().map(|(n, _)| n.as_str()).collect();
        let values = members.iter().map(|&i| field[i]).collect();
        (subset(set, &members, &names), values)
    }

    /// The ranks front to back as every ray of `camera` meets their domains:
    /// at each split the side of the eye first (an orthographic camera's:
    /// the side its rays leave).
    pub fn visibility_order(&self, camera: &CameraBasis) -> Vec<usize> {
        let mut out = Vec::with_capacity(self.domains.len());
        let mut stack = vec![0usize];
        while let Some(at) = stack.pop() {
            if out.len() >= self.domains.len() {
                break;
            }
            match self.nodes.get(at) {
                Some(KdNode::Leaf(rank)) => out.push(*rank),
                Some(&KdNode::Split {
                    axis,
                    plane,
                    below,
                    above,
                }) => {
                    let below_first = match camera.ortho_half_height {
                        Some(_) => camera.forward[axis] >= 0.0,
                        None => camera.eye[axis] < plane as f64,
                    };
                    // (A stack: the far side is pushed first.)
                    let (near, far) = if below_first {
                        (below, above)
                    } else {
                        (above, below)
                    };
                    stack.push(far);
                    stack.push(near);
                }
                None => break,
            }
        }
        out
    }
}

/// The particles `indices` of `set` as a set of their own, with the fields
/// named in `keep` (the others dropped, so less crosses the network).
pub fn subset(set: &ParticleSet, indices: &[usize], keep: &[&str]) -> ParticleSet {
    ParticleSet {
        positions: indices.iter().map(|&i| set.positions[i]).collect(),
        support: indices.iter().map(|&i| set.support[i]).collect(),
        fields: set
            .fields
            .iter()
            .filter(|(name, _)| keep.contains(&name.as_str()))
            .map(|(name, v)| (name.clone(), indices.iter().map(|&i| v[i]).collect()))
            .collect(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// n particles in the unit cube with supports 0.02..0.05 (a fixed LCG).
    fn set(n: usize) -> ParticleSet {
        let mut state = 0x2545_f491_4f6c_dd1du64;
        let mut next = || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (state >> 40) as f32 / (1u64 << 24) as f32
        };
        let mut s = ParticleSet::default();
        for _ in 0..n {
            s.positions.push([next(), next(), next()]);
            s.support.push(0.02 + 0.03 * next());
        }
        s
    }

    #[test]
    fn domains_tile_the_box_and_balance_the_count() {
        let s = set(1000);
        for ranks in [1, 2, 3, 4, 7] {
            let d = Decomposition::new(&s, ranks);
            let mut counts = vec![0usize; ranks];
            for p in &s.positions {
                let r = d.owner(*p);
                let (lo, hi) = d.domains[r];
                assert!(
                    (0..3).all(|a| lo[a] <= p[a] && p[a] < hi[a]),
                    "{ranks}: {p:?}"
                );
                counts[r] += 1;
            }
            let ideal = 1000.0 / ranks as f64;
            assert!(
                counts
                    .iter()
                    .all(|&c| (c as f64 - ideal).abs() <= 0.02 * ideal + 2.0),
                "{ranks}: {counts:?}"
            );
            // Volumes add up to the box's: the domains tile it.
            let vol = |(lo, hi): ([f32; 3], [f32; 3])| -> f64 {
                (0..3).map(|a| (hi[a] - lo[a]) as f64).product()
            };
            let (lo, hi) = Decomposition::new(&s, 1).domains[0];
            let total: f64 = d.domains.iter().map(|b| vol(*b)).sum();
            assert!((total - vol((lo, hi))).abs() < 1e-6 * vol((lo, hi)));
        }
    }

    #[test]
    fn members_hold_every_particle_that_reaches_the_domain() {
        let s = set(2000);
        let d = Decomposition::new(&s, 4);
        for r in 0..4 {
            let members = d.members(&s, r);
            let (lo, hi) = d.domains[r];
            // Every own particle, and ghosts only within their support of the box.
            for (i, p) in s.positions.iter().enumerate() {
                if d.owner(*p) == r {
                    assert!(members.contains(&i));
                }
            }
            let ghosts = members
                .iter()
                .filter(|&&i| d.owner(s.positions[i]) != r)
                .count();
            assert!(ghosts > 0 && ghosts < members.len());
            for &i in &members {
                let p = s.positions[i];
                let gap = (0..3)
                    .map(|a| (lo[a] - p[a]).max(p[a] - hi[a]).max(0.0))
                    .fold(0f32, f32::max);
                assert!(gap < s.support[i]);
            }
        }
    }

    #[test]
    fn visibility_order_puts_the_eye_side_first() {
        let s = set(500);
        let d = Decomposition::new(&s, 4);
        let (lo, hi) = Decomposition::new(&s, 1).domains[0];
        let centre = [0, 1, 2].map(|a| 0.5 * (lo[a] + hi[a]) as f64);
        for eye in [[-3.0, 0.4, 0.5], [4.0, 0.6, 0.2], [0.5, 5.0, -2.0]] {
            for ortho in [false, true] {
                let camera = crate::Camera {
                    position: eye,
                    target: centre,
                    up: [0.0, 0.0, 1.0],
                    fov_y_deg: 40.0,
                    ortho,
                };
                let b = camera.basis().unwrap();
                let order = d.visibility_order(&b);
                let mut sorted = order.clone();
                sorted.sort();
                assert_eq!(sorted, vec![0, 1, 2, 3]);
                // Along the ray to the centre, the domains come in that order.
                let o = b.origin(0, 0, 1, 1);
                let dir = (glam::DVec3::from(centre) - o).normalize();
                let mut seen = Vec::new();
                for k in 0..4000 {
                    let x = o + dir * (k as f64 * 0.002);
                    let r = d.owner([x.x as f32, x.y as f32, x.z as f32]);
                    if seen.last() != Some(&r) {
                        seen.push(r);
                    }
                }
                let positions: Vec<usize> = seen
                    .iter()
                    .map(|r| order.iter().position(|o| o == r).unwrap())
                    .collect();
                assert!(
                    positions.windows(2).all(|w| w[0] < w[1]),
                    "{eye:?}: {seen:?} against {order:?}"
                );
            }
        }
    }
}
