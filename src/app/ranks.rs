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
//! The geometry is [`crate::octree::split`], which also splits a set too
//! large for one device's bindings (plain Rust, tested without MPI); the
//! MPI plumbing is `mpi_render` (feature `mpi`).

pub use crate::octree::split::{subset, Decomposition};
pub use crate::render::tc::composite_in_order;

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
    use crate::render::Image;
    use crate::render::{RenderReport, RenderSettings};
    use crate::ParticleSet;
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
        let (image, report) =
            tc.render_segment(&ctx, set, values, &job.settings, &job.switches, &segment)?;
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
            // What it sent counts this result too: the tag, the stats' length
            // and the stats (whose own length depends on the count), the image.
            let fixed = chain_sent + 1 + 8 + std::mem::size_of_val(&c.image.pixels[..]) as u64;
            let mut stats_len = 0;
            for _ in 0..4 {
                c.stats.bytes_sent = fixed + stats_len;
                let n = serde_json::to_vec(&c.stats).map_or(0, |v| v.len() as u64);
                if n == stats_len {
                    break;
                }
                stats_len = n;
            }
            c
        });
        ranks.send(0, TAG_RESULT, &result_message(&result));
        Ok(())
    }
}
