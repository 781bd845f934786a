//! Sort-last rendering across ranks (`mpirun -np N topocast render`).
//!
//! The particles are split by a k-d tree balanced by count along the longest
//! axis of each part; every rank takes the particles whose support reaches
//! its domain (its own and the ghosts beside it), builds its own octree and
//! casts the samples of every ray that lie in its domain
//! ([`crate::render::tc::Segment`]). The domains tile space, so each sample
//! is cast by exactly one rank, with every particle that reaches it.
//!
//! Compositing follows the k-d tree's visibility order, front to back. A
//! rank's ray starts from the opacity the rays brought from the domains in
//! front and stops where a whole ray's early termination would: so the
//! ranks run one after another along that order, each passing its opacity
//! image to the next, and rank 0 sums their premultiplied colours
//! (direct send). The image equals a single process's to f32 rounding.
//!
//! This module's geometry is plain Rust (tested without MPI); the MPI
//! plumbing is `mpi_render` (feature `mpi`).

use crate::data::camera::CameraBasis;
use crate::render::Image;
use crate::ParticleSet;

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

/// The ranks' domains: half-open boxes `lo <= x < hi` that tile the
/// particles' support box, one per rank, with their k-d tree.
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

/// The ranks' segment images in visibility order, composited: each holds
/// its segment's premultiplied colour (its rays started from the opacity of
/// those in front, so the colours add) and the opacity after it, so the
/// last one's is the whole ray's.
pub fn composite_in_order(parts: &[&Image]) -> Option<Image> {
    let last = parts.last()?;
    let mut out = Image {
        width: last.width,
        height: last.height,
        pixels: last.pixels.clone(),
    };
    for (i, px) in out.pixels.iter_mut().enumerate() {
        let mut rgb = [0f32; 3];
        for part in parts {
            let p = part.pixels[i];
            for c in 0..3 {
                rgb[c] += p[c];
            }
        }
        px[..3].copy_from_slice(&rgb);
    }
    Some(out)
}

/// The environment variable that makes one rank fail as if its device had
/// (`TOPOCAST_FAIL_RANK=R`): how the tests check that a rank's failure ends
/// the whole run with its error on rank 0.
pub const FAIL_RANK_ENV: &str = "TOPOCAST_FAIL_RANK";

#[cfg(feature = "mpi")]
pub mod mpi_render {
    //! The MPI side of [`super`]: launch detection, the job rank 0 sends,
    //! the chain of segment casts and the results rank 0 gathers. Every
    //! message is bytes: a tag byte (0 data, 1 error) and its payload, so a
    //! rank that fails passes its error on instead of leaving a peer waiting.
    use super::*;
    use crate::error::{Error, Result};
    use crate::render::stats::RankStats;
    use crate::render::tc::{Segment, TcRenderer, TcSwitches};
    use crate::render::{RenderReport, RenderSettings};
    use mpi::topology::SimpleCommunicator;
    use mpi::traits::*;

    const TAG_JOB: i32 = 1;
    const TAG_PARTICLES: i32 = 2;
    const TAG_ALPHA: i32 = 3;
    const TAG_RESULT: i32 = 4;

    /// MPI, when this process was launched by `mpirun` with more than one rank.
    pub struct Ranks {
        _universe: mpi::environment::Universe,
        world: SimpleCommunicator,
        /// Whether rank 0 sent the other ranks their job.
        job_sent: std::cell::Cell<bool>,
    }

    impl Ranks {
        /// MPI initialised where `mpirun` (Open MPI, or a PMI launcher) started
        /// more than one rank; `None` otherwise (a plain run never touches MPI).
        pub fn from_launcher() -> Option<Ranks> {
            let size = ["OMPI_COMM_WORLD_SIZE", "PMI_SIZE", "PMIX_SIZE"]
                .iter()
                .find_map(|v| std::env::var(v).ok())
                .and_then(|s| s.parse::<usize>().ok())?;
            if size < 2 {
                return None;
            }
            let universe = mpi::initialize()?;
            let world = universe.world();
            Some(Ranks {
                _universe: universe,
                world,
                job_sent: std::cell::Cell::new(false),
            })
        }

        /// This process's rank.
        pub fn rank(&self) -> usize {
            self.world.rank() as usize
        }

        /// The number of ranks.
        pub fn size(&self) -> usize {
            self.world.size() as usize
        }

        /// The rank within this node (the launcher's local rank): which GPU to take.
        pub fn local_rank(&self) -> usize {
            [
                "OMPI_COMM_WORLD_LOCAL_RANK",
                "MPI_LOCALRANKID",
                "PMI_LOCAL_RANK",
            ]
            .iter()
            .find_map(|v| std::env::var(v).ok())
            .and_then(|s| s.parse().ok())
            .unwrap_or(0)
        }

        fn send(&self, to: usize, tag: i32, message: &[u8]) -> u64 {
            self.world
                .process_at_rank(to as i32)
                .send_with_tag(message, tag);
            message.len() as u64
        }

        fn receive(&self, from: usize, tag: i32) -> Vec<u8> {
            self.world
                .process_at_rank(from as i32)
                .receive_vec_with_tag::<u8>(tag)
                .0
        }

        /// Rank 0, where the command fails before any job went out: tells
        /// every other rank to stop, with the error.
        pub fn abort_job(&self, error: &str) {
            if self.job_sent.replace(true) {
                return;
            }
            for r in 1..self.size() {
                self.send(r, TAG_JOB, &error_message(error));
            }
        }
    }

    fn data_message(payload: &[u8]) -> Vec<u8> {
        let mut m = Vec::with_capacity(payload.len() + 1);
        m.push(0);
        m.extend_from_slice(payload);
        m
    }

    fn error_message(error: &str) -> Vec<u8> {
        let mut m = vec![1u8];
        m.extend_from_slice(error.as_bytes());
        m
    }

    fn open(message: Vec<u8>) -> std::result::Result<Vec<u8>, String> {
        match message.split_first() {
            Some((0, payload)) => Ok(payload.to_vec()),
            Some((_, text)) => Err(String::from_utf8_lossy(text).into_owned()),
            None => Err("an empty message".into()),
        }
    }

    /// What rank 0 sends every rank: the view, the decomposition and the order.
    #[derive(serde::Serialize, serde::Deserialize)]
    struct Job {
        settings: RenderSettings,
        switches: TcSwitches,
        field: String,
        decomposition: Decomposition,
        order: Vec<usize>,
    }

    /// A rank's segment, cast: its image and what it did.
    struct Cast {
        image: Image,
        stats: RankStats,
    }

    fn cast(
        ranks: &Ranks,
        job: &Job,
        set: &ParticleSet,
        ghosts: usize,
        incoming: Vec<f32>,
    ) -> Result<Cast> {
        let rank = ranks.rank();
        if std::env::var(FAIL_RANK_ENV)
            .ok()
            .and_then(|s| s.parse::<usize>().ok())
            == Some(rank)
        {
            return Err(Error::Unsupported(format!(
                "the device was lost (a failure injected by {FAIL_RANK_ENV}={rank})"
            )));
        }
        let ctx = crate::gpu::Context::with_options(crate::gpu::ContextOptions {
            nth: Some(ranks.local_rank()),
            ..Default::default()
        })?;
        let tc = TcRenderer::new(&ctx)?;
        let (_, values) = set.select_field(Some(&job.field))?;
        let (lo, hi) = job.decomposition.domains[rank];
        let segment = Segment { lo, hi, incoming };
        let (image, report) = if set.is_empty() {
            // Nothing reaches this domain: its rays pass through unchanged.
            let pixels = segment
                .incoming
                .iter()
                .map(|&a| [0.0, 0.0, 0.0, a])
                .collect();
            (
                Image {
                    width: job.settings.width,
                    height: job.settings.height,
                    pixels,
                },
                RenderReport::default(),
            )
        } else {
            tc.render_segment(&ctx, set, values, &job.settings, &job.switches, &segment)?
        };
        let stage = |name: &str| {
            report
                .timings_ms
                .iter()
                .filter(|(n, _)| n == name)
                .map(|(_, t)| t)
                .sum::<f64>()
        };
        let device = ctx.info().name.clone();
        let validation = crate::gpu::validation_message_count();
        if validation > 0 {
            return Err(Error::Unsupported(format!(
                "rank {rank}: {validation} Vulkan validation message(s)"
            )));
        }
        Ok(Cast {
            image,
            stats: RankStats {
                rank,
                order: job.order.iter().position(|&r| r == rank).unwrap_or(0),
                particles: set.len(),
                ghosts,
                build_ms: stage("build"),
                cast_ms: stage("cast"),
                device,
                fallbacks: report.fallbacks,
                ..Default::default()
            },
        })
    }

    /// This rank's link of the chain: the opacity from the rank in front,
    /// the cast, the opacity on to the rank behind (or the error, so that
    /// nobody waits on a failed rank).
    fn chain(
        ranks: &Ranks,
        job: &Job,
        set: &ParticleSet,
        ghosts: usize,
    ) -> (std::result::Result<Cast, String>, f64, u64) {
        let rank = ranks.rank();
        let at = job.order.iter().position(|&r| r == rank).unwrap_or(0);
        let pixels = job.settings.width as usize * job.settings.height as usize;
        let waited = std::time::Instant::now();
        let incoming = if at == 0 {
            Ok(vec![0f32; pixels])
        } else {
            let prev = job.order[at - 1];
            open(ranks.receive(prev, TAG_ALPHA))
                .map(|bytes| bytemuck::pod_collect_to_vec::<u8, f32>(&bytes))
                .map_err(|e| format!("not cast: a rank in front failed: {e}"))
        };
        let wait_ms = waited.elapsed().as_secs_f64() * 1e3;
        let result = incoming.and_then(|a| {
            cast(ranks, job, set, ghosts, a).map_err(|e| format!("rank {rank}: {e}"))
        });
        let mut sent = 0;
        if let Some(&next) = job.order.get(at + 1) {
            let message = match &result {
                Ok(c) => {
                    let alpha: Vec<f32> = c.image.pixels.iter().map(|p| p[3]).collect();
                    data_message(bytemuck::cast_slice(&alpha))
                }
                Err(e) => error_message(e),
            };
            sent += ranks.send(next, TAG_ALPHA, &message);
        }
        (result, wait_ms, sent)
    }

    fn result_message(cast: &std::result::Result<Cast, String>) -> Vec<u8> {
        match cast {
            Ok(c) => {
                let stats = serde_json::to_vec(&c.stats).unwrap_or_default();
                let mut payload = (stats.len() as u64).to_le_bytes().to_vec();
                payload.extend_from_slice(&stats);
                payload.extend_from_slice(bytemuck::cast_slice(&c.image.pixels));
                data_message(&payload)
            }
            Err(e) => error_message(e),
        }
    }

    fn parse_result(
        message: Vec<u8>,
        width: u32,
        height: u32,
    ) -> std::result::Result<Cast, String> {
        let payload = open(message)?;
        let bad = || "a malformed result".to_string();
        let len = u64::from_le_bytes(
            payload
                .get(..8)
                .ok_or_else(bad)?
                .try_into()
                .map_err(|_| bad())?,
        ) as usize;
        let stats: RankStats =
            serde_json::from_slice(payload.get(8..8 + len).ok_or_else(bad)?).map_err(|_| bad())?;
        let pixels: Vec<[f32; 4]> = bytemuck::pod_collect_to_vec(&payload[8 + len..]);
        if pixels.len() != width as usize * height as usize {
            return Err(bad());
        }
        Ok(Cast {
            image: Image {
                width,
                height,
                pixels,
            },
            stats,
        })
    }

    /// Rank 0: renders `set` across every rank (tc, exact switches, DVR).
    /// Returns the composited image, a report whose fallbacks are the union
    /// of the ranks', and each rank's stats; the first failed rank's error
    /// otherwise (after every rank has finished or passed the error on).
    pub fn render(
        ranks: &Ranks,
        set: &ParticleSet,
        field: &str,
        settings: &RenderSettings,
        switches: &TcSwitches,
    ) -> Result<(Image, RenderReport, Vec<RankStats>)> {
        let n = ranks.size();
        let decomposition = Decomposition::new(set, n);
        let order = decomposition.visibility_order(&settings.camera.basis()?);
        let job = Job {
            settings: settings.clone(),
            switches: *switches,
            field: field.to_string(),
            decomposition,
            order,
        };
        let job_bytes = serde_json::to_vec(&job).map_err(|e| Error::Invalid(e.to_string()))?;
        let mut keep = vec![field];
        keep.extend(["mass", "density"]);
        let mut sent = 0;
        let mut own = None;
        ranks.job_sent.set(true);
        for r in 0..n {
            let members = job.decomposition.members(set, r);
            let ghosts = members
                .iter()
                .filter(|&&i| job.decomposition.owner(set.positions[i]) != r)
                .count();
            let part = subset(set, &members, &keep);
            if r == 0 {
                own = Some((part, ghosts));
            } else {
                sent += ranks.send(r, TAG_JOB, &data_message(&job_bytes));
                let mut bytes = (ghosts as u64).to_le_bytes().to_vec();
                bytes.extend(part.to_binary());
                sent += ranks.send(r, TAG_PARTICLES, &data_message(&bytes));
            }
        }
        let (part, ghosts) = own.unwrap_or_default();
        let (mine, wait_ms, chain_sent) = chain(ranks, &job, &part, ghosts);
        drop(part);
        let mut results = vec![mine];
        for r in 1..n {
            results.push(parse_result(
                ranks.receive(r, TAG_RESULT),
                settings.width,
                settings.height,
            ));
        }
        let mut casts = Vec::with_capacity(n);
        let mut errors = Vec::new();
        for result in results {
            match result {
                Ok(c) => casts.push(c),
                Err(e) => errors.push(e),
            }
        }
        // The rank that failed, not those it stopped.
        if let Some(e) = errors
            .iter()
            .find(|e| !e.contains("not cast: a rank in front failed"))
            .or(errors.first())
        {
            return Err(Error::Unsupported(format!(
                "the run across {n} ranks failed, no image written: {e}"
            )));
        }
        casts.sort_by_key(|c| c.stats.order);
        let start = std::time::Instant::now();
        let parts: Vec<&Image> = casts.iter().map(|c| &c.image).collect();
        let image = composite_in_order(&parts)
            .ok_or_else(|| Error::Invalid("no rank cast anything".into()))?;
        let composite_ms = start.elapsed().as_secs_f64() * 1e3;
        let mut stats: Vec<RankStats> = casts.into_iter().map(|c| c.stats).collect();
        stats.sort_by_key(|s| s.rank);
        if let Some(s) = stats.first_mut() {
            s.wait_ms = wait_ms;
            s.composite_ms = composite_ms;
            s.bytes_sent = sent + chain_sent;
        }
        let mut fallbacks: Vec<String> = Vec::new();
        for s in &stats {
            for f in &s.fallbacks {
                fallbacks.push(format!("rank {}: {f}", s.rank));
            }
        }
        // The frame's time: builds run side by side, casts one after another.
        let build = stats.iter().map(|s| s.build_ms).fold(0.0, f64::max);
        let cast: f64 = stats.iter().map(|s| s.cast_ms).sum();
        let report = RenderReport {
            timings_ms: vec![
                ("build".into(), build),
                ("cast".into(), cast),
                ("composite".into(), composite_ms),
            ],
            fallbacks,
            ..Default::default()
        };
        Ok((image, report, stats))
    }

    /// Every rank but 0: takes the job and its particles from rank 0, casts
    /// its link of the chain and sends rank 0 the result (or its error).
    /// Returns Err where rank 0 called the run off before any job went out.
    pub fn serve(ranks: &Ranks) -> Result<()> {
        let job = match open(ranks.receive(0, TAG_JOB)) {
            Ok(bytes) => serde_json::from_slice::<Job>(&bytes)
                .map_err(|e| Error::Invalid(format!("a malformed job: {e}")))?,
            Err(e) => return Err(Error::Unsupported(format!("rank 0 stopped the run: {e}"))),
        };
        let particles = open(ranks.receive(0, TAG_PARTICLES))
            .map_err(Error::Unsupported)
            .and_then(|bytes| {
                let ghosts = u64::from_le_bytes(
                    bytes
                        .get(..8)
                        .and_then(|b| b.try_into().ok())
                        .ok_or_else(|| Error::Invalid("a malformed particle message".into()))?,
                ) as usize;
                let set = ParticleSet::from_binary(&bytes[8..], std::path::Path::new("<rank 0>"))?;
                Ok((set, ghosts))
            });
        let (result, wait_ms, chain_sent) = match particles {
            Ok((set, ghosts)) => chain(ranks, &job, &set, ghosts),
            Err(e) => {
                let e = format!("rank {}: {e}", ranks.rank());
                // Pass the error along the chain too, so that nobody waits.
                let at = job
                    .order
                    .iter()
                    .position(|&r| r == ranks.rank())
                    .unwrap_or(0);
                if at > 0 {
                    let _ = ranks.receive(job.order[at - 1], TAG_ALPHA);
                }
                let mut sent = 0;
                if let Some(&next) = job.order.get(at + 1) {
                    sent = ranks.send(next, TAG_ALPHA, &error_message(&e));
                }
                (Err(e), 0.0, sent)
            }
        };
        let result = result.map(|mut c| {
            c.stats.wait_ms = wait_ms;
            c.stats.bytes_sent = chain_sent;
            c
        });
        let mut message = result_message(&result);
        if let Ok(c) = &result {
            // The result's own bytes count too.
            let mut stats = c.stats.clone();
            stats.bytes_sent += message.len() as u64;
            message = result_message(&Ok(Cast {
                image: c.image.clone(),
                stats,
            }));
        }
        ranks.send(0, TAG_RESULT, &message);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn set(n: usize) -> ParticleSet {
        crate::sim::scenes::random_set(n, 0.02, 0.05, 5)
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

    #[test]
    fn composite_adds_colours_and_keeps_the_last_opacity() {
        let img = |c: f32, a: f32| Image {
            width: 1,
            height: 1,
            pixels: vec![[c, c, c, a]],
        };
        let front = img(0.3, 0.5);
        let back = img(0.2, 0.9);
        let out = composite_in_order(&[&front, &back]).unwrap();
        assert_eq!(out.pixels[0], [0.5, 0.5, 0.5, 0.9]);
        assert!(composite_in_order(&[]).is_none());
    }
}
