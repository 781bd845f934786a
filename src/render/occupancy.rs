//! Occupancy models after NVIDIA's occupancy calculator, for the paper's
//! section 7.3: how many workgroups (CUDA blocks) of a kernel fit on one
//! multiprocessor at once, given its threads, registers per thread and shared
//! memory, and which resource runs out first.
//!
//! `gtx280` (compute capability 1.3) reproduces the paper's 31.3 % for tc
//! (64 threads, 45 registers, about 1900 bytes of shared memory) and 50 % for
//! the basic raycaster (limited by 8 blocks per multiprocessor). The limits of
//! each model are in `../shared/guides/facts.md`; the allocation granularities
//! are the occupancy calculator's.

use crate::error::{Error, Result};
use serde::Serialize;

/// How a multiprocessor hands out registers.
#[derive(Clone, Copy, Debug, Serialize)]
pub enum RegisterAllocation {
    /// Compute capability 1.x: per block, rounded up to `unit` registers.
    PerBlock {
        /// Allocation unit: a block's registers (threads x registers) round up to it.
        unit: u32,
    },
    /// 2.0 and later: per warp, rounded up to `unit` registers.
    PerWarp {
        /// Allocation unit: a warp's registers (warp size x registers) round up to it.
        unit: u32,
    },
}

/// One multiprocessor's limits.
#[derive(Clone, Debug, Serialize)]
pub struct DeviceModel {
    /// Short name the CLI and reports use: `gtx280`, `gtx480`, `h100` or `device`.
    pub name: &'static str,
    /// The GPU and its compute capability, in words.
    pub description: String,
    /// Threads per warp (the subgroup size for the Vulkan device).
    pub warp_size: u32,
    /// Most threads resident on one multiprocessor at once.
    pub max_threads: u32,
    /// Most blocks (workgroups) resident on one multiprocessor at once.
    pub max_blocks: u32,
    /// Most threads one block may have.
    pub max_threads_per_block: u32,
    /// None where the device does not say (the current Vulkan device).
    pub registers: Option<u32>,
    /// How registers are handed out and rounded.
    pub register_allocation: RegisterAllocation,
    /// Shared memory of one multiprocessor, in bytes.
    pub shared_bytes: u32,
    /// Most shared memory one block may use, in bytes.
    pub max_shared_bytes_per_block: u32,
    /// A block's shared memory (plus the reserve) rounds up to this many bytes.
    pub shared_granularity: u32,
    /// Shared memory the driver keeps per block (1 KiB from compute capability 8.0 on).
    pub shared_reserved_per_block: u32,
}

/// What a kernel asks of a multiprocessor.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct KernelUse {
    /// Threads (invocations) per block (workgroup).
    pub threads: u32,
    /// None where the driver does not report them: the model then leaves
    /// registers out (an upper bound on occupancy).
    pub registers: Option<u32>,
    /// Shared memory per block, in bytes.
    pub shared_bytes: u32,
}

/// The resource that caps the blocks per multiprocessor (ties go to the first listed).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Limiter {
    /// The most blocks a multiprocessor holds.
    Blocks,
    /// The most threads (warps) a multiprocessor holds.
    Threads,
    /// The multiprocessor's shared memory.
    #[serde(rename = "shared memory")]
    SharedMemory,
    /// The multiprocessor's register file.
    Registers,
}

impl Limiter {
    /// The limiter in words, as the JSON spells it.
    pub fn name(self) -> &'static str {
        match self {
            Limiter::Blocks => "blocks",
            Limiter::Threads => "threads",
            Limiter::SharedMemory => "shared memory",
            Limiter::Registers => "registers",
        }
    }
}

/// Blocks per multiprocessor each resource allows (None: not a limit, or unknown).
#[derive(Clone, Copy, Debug, Serialize)]
pub struct BlockLimits {
    /// The model's most blocks per multiprocessor.
    pub blocks: u32,
    /// Blocks whose warps fit the multiprocessor's most threads.
    pub threads: u32,
    /// Blocks whose shared memory fits; `None` for a kernel without shared memory.
    pub shared_memory: Option<u32>,
    /// Blocks whose registers fit; `None` where registers are unknown.
    pub registers: Option<u32>,
}

/// A kernel's modelled occupancy on one multiprocessor model.
#[derive(Clone, Debug, Serialize)]
pub struct Occupancy {
    /// The model's name (`DeviceModel::name`).
    pub model: &'static str,
    /// Active warps over the most warps a multiprocessor holds.
    pub occupancy: f64,
    /// Blocks resident at once: the smallest of `limits`.
    pub blocks_per_multiprocessor: u32,
    /// Threads resident at once: blocks x threads per block.
    pub active_threads: u32,
    /// The resource that sets `blocks_per_multiprocessor`.
    pub limited_by: Limiter,
    /// Blocks each resource alone would allow.
    pub limits: BlockLimits,
    /// False where registers were unknown and left out (occupancy is then an upper bound).
    pub registers_counted: bool,
}

fn round_up(x: u64, unit: u64) -> u64 {
    if unit <= 1 {
        x
    } else {
        x.div_ceil(unit) * unit
    }
}

impl DeviceModel {
    /// NVIDIA GTX 280 (compute capability 1.3), the paper's GPU.
    pub fn gtx280() -> Self {
        DeviceModel {
            name: "gtx280",
            description: "NVIDIA GTX 280, compute capability 1.3".into(),
            warp_size: 32,
            max_threads: 1024,
            max_blocks: 8,
            max_threads_per_block: 512,
            registers: Some(16384),
            register_allocation: RegisterAllocation::PerBlock { unit: 512 },
            shared_bytes: 16384,
            max_shared_bytes_per_block: 16384,
            shared_granularity: 512,
            shared_reserved_per_block: 0,
        }
    }

    /// NVIDIA GTX 480 (compute capability 2.0, Fermi).
    pub fn gtx480() -> Self {
        DeviceModel {
            name: "gtx480",
            description: "NVIDIA GTX 480, compute capability 2.0".into(),
            warp_size: 32,
            max_threads: 1536,
            max_blocks: 8,
            max_threads_per_block: 1024,
            registers: Some(32768),
            register_allocation: RegisterAllocation::PerWarp { unit: 64 },
            shared_bytes: 48 * 1024,
            max_shared_bytes_per_block: 48 * 1024,
            shared_granularity: 128,
            shared_reserved_per_block: 0,
        }
    }

    /// NVIDIA H100 (compute capability 9.0, Hopper).
    pub fn h100() -> Self {
        DeviceModel {
            name: "h100",
            description: "NVIDIA H100, compute capability 9.0".into(),
            warp_size: 32,
            max_threads: 2048,
            max_blocks: 32,
            max_threads_per_block: 1024,
            registers: Some(65536),
            register_allocation: RegisterAllocation::PerWarp { unit: 256 },
            shared_bytes: 228 * 1024,
            max_shared_bytes_per_block: 227 * 1024,
            shared_granularity: 128,
            shared_reserved_per_block: 1024,
        }
    }

    /// The current Vulkan device, from what Vulkan says of it: Vulkan names no
    /// multiprocessor, so one workgroup's limits (shared memory, invocations)
    /// stand for one, the subgroup size for the warp, and registers are unknown.
    pub fn vulkan_device(info: &crate::gpu::DeviceInfo) -> Self {
        let warp = info.subgroup_size.max(1);
        DeviceModel {
            name: "device",
            description: format!(
                "{} (Vulkan limits of one workgroup taken as one multiprocessor; registers unknown)",
                info.name
            ),
            warp_size: warp,
            max_threads: info.max_workgroup_invocations,
            max_blocks: (info.max_workgroup_invocations / warp).max(1),
            max_threads_per_block: info.max_workgroup_invocations,
            registers: None,
            register_allocation: RegisterAllocation::PerWarp { unit: 1 },
            shared_bytes: info.max_shared_memory_bytes,
            max_shared_bytes_per_block: info.max_shared_memory_bytes,
            shared_granularity: 1,
            shared_reserved_per_block: 0,
        }
    }

    /// Every model a report covers: gtx280, gtx480, h100 and the current device.
    pub fn all(info: &crate::gpu::DeviceInfo) -> Vec<Self> {
        vec![
            Self::gtx280(),
            Self::gtx480(),
            Self::h100(),
            Self::vulkan_device(info),
        ]
    }

    /// The fixed models by name: gtx280, gtx480, h100.
    pub fn named(name: &str) -> Result<Self> {
        match name {
            "gtx280" => Ok(Self::gtx280()),
            "gtx480" => Ok(Self::gtx480()),
            "h100" => Ok(Self::h100()),
            other => Err(Error::Invalid(format!(
                "no occupancy model '{other}' (gtx280, gtx480, h100, device)"
            ))),
        }
    }

    /// Occupancy of a kernel on this multiprocessor. A kernel that cannot run
    /// at all (too many threads or too much shared memory for one block) is an error.
    pub fn occupancy(&self, k: &KernelUse) -> Result<Occupancy> {
        if k.threads == 0 || k.threads > self.max_threads_per_block {
            return Err(Error::Invalid(format!(
                "{}: {} threads per block (1..={} allowed)",
                self.name, k.threads, self.max_threads_per_block
            )));
        }
        if k.shared_bytes > self.max_shared_bytes_per_block {
            return Err(Error::Invalid(format!(
                "{}: {} bytes of shared memory per block, at most {} fit",
                self.name, k.shared_bytes, self.max_shared_bytes_per_block
            )));
        }
        let warps = k.threads.div_ceil(self.warp_size);
        let max_warps = self.max_threads / self.warp_size;
        let by_blocks = self.max_blocks;
        let by_threads = max_warps / warps;
        let by_shared = (k.shared_bytes > 0).then(|| {
            let per_block = round_up(
                (k.shared_bytes + self.shared_reserved_per_block) as u64,
                self.shared_granularity as u64,
            );
            (self.shared_bytes as u64 / per_block) as u32
        });
        let by_registers = match (self.registers, k.registers) {
            (Some(file), Some(r)) if r > 0 => {
                let per_block = match self.register_allocation {
                    RegisterAllocation::PerBlock { unit } => {
                        round_up(k.threads as u64 * r as u64, unit as u64)
                    }
                    RegisterAllocation::PerWarp { unit } => {
                        warps as u64 * round_up(self.warp_size as u64 * r as u64, unit as u64)
                    }
                };
                Some((file as u64 / per_block) as u32)
            }
            _ => None,
        };
        // Ties go to the first in this order: the paper calls basic "limited
        // by 8 blocks" where its registers would also allow exactly 8.
        let mut limited_by = Limiter::Blocks;
        let mut blocks = by_blocks;
        for (limit, limiter) in [
            (Some(by_threads), Limiter::Threads),
            (by_shared, Limiter::SharedMemory),
            (by_registers, Limiter::Registers),
        ] {
            if let Some(n) = limit {
                if n < blocks {
                    blocks = n;
                    limited_by = limiter;
                }
            }
        }
        let active_warps = blocks * warps;
        Ok(Occupancy {
            model: self.name,
            occupancy: active_warps as f64 / max_warps as f64,
            blocks_per_multiprocessor: blocks,
            active_threads: blocks * k.threads,
            limited_by,
            limits: BlockLimits {
                blocks: by_blocks,
                threads: by_threads,
                shared_memory: by_shared,
                registers: by_registers,
            },
            registers_counted: by_registers.is_some(),
        })
    }
}

/// One pipeline's resources and its modelled occupancy on each model.
#[derive(Clone, Debug, Serialize)]
pub struct PipelineUse {
    /// Shader name (path under `glsl/`), with the tc switches of a variant.
    pub name: String,
    /// (SpecId, value) the pipeline is built with.
    pub specialization: Vec<(u32, u32)>,
    /// Local workgroup size x, y, z, reflected under `specialization`.
    pub workgroup_size: [u32; 3],
    /// Invocations per workgroup: the product of `workgroup_size`.
    pub threads: u32,
    /// Reflected from the SPIR-V under `specialization`.
    pub shared_bytes: u32,
    /// Each shared variable of the shader: (name, bytes).
    pub shared_variables: Vec<(String, u32)>,
    /// tc only: its shared memory by the items of the paper's section 7.3
    /// (empty for other pipelines).
    pub shared_items: Vec<SharedItem>,
    /// The device's subgroup size.
    pub subgroup_size: u32,
    /// Registers per invocation, where the driver reports them.
    pub registers: Option<u32>,
    /// Every statistic the driver reported for the pipeline (name, value).
    pub statistics: Vec<(String, f64)>,
    /// Where the modelled registers come from: the driver, `--registers`, or left out.
    pub registers_note: String,
    /// Per model: the occupancy, or why the pipeline does not fit it.
    pub models: Vec<ModelResult>,
}

/// One item of tc's shared-memory budget (glsl/raycast/tc_shared.glsl).
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct SharedItem {
    /// The item in words (`other` for variables no item claims).
    pub item: &'static str,
    /// Shared memory of its variables, in bytes (0 for items kept in registers).
    pub bytes: u32,
    /// The shared variables it is made of.
    pub variables: Vec<String>,
    /// What the paper's section 7.3 gives for it (8x8x3 packet), where it does.
    pub paper_bytes: Option<u32>,
}

/// tc's shared variables grouped as the paper's section 7.3 itemises a
/// packet's shared memory: slab cache (weighted: numerator and denominator),
/// node cache, key stack, and the packet's exchange between subgroups.
pub fn tc_shared_items(variables: &[(String, u32)]) -> Vec<SharedItem> {
    // The node cache and the key stack live in each subgroup's registers
    // (glsl/raycast/tc.comp): listed with no shared bytes, beside the paper's.
    let groups: [(&'static str, &[&str], Option<u32>); 4] = [
        (
            "slab cache (numerator and denominator of every slab sample)",
            &["slab_num", "slab_den"],
            Some(1536),
        ),
        (
            "node cache (in registers: the subgroup's corner nodes)",
            &[],
            Some(300),
        ),
        (
            "key stack (appendix A, in registers across the subgroup)",
            &[],
            None,
        ),
        (
            "packet exchange (iso and mixed modes: stop, cost, skip; 3 slabs)",
            &["exchange", "packet_unfinished"],
            None,
        ),
    ];
    let mut items: Vec<SharedItem> = groups
        .iter()
        .map(|(item, _, paper)| SharedItem {
            item,
            bytes: 0,
            variables: Vec::new(),
            paper_bytes: *paper,
        })
        .collect();
    let mut other = SharedItem {
        item: "other",
        bytes: 0,
        variables: Vec::new(),
        paper_bytes: None,
    };
    for (name, bytes) in variables {
        let slot = groups
            .iter()
            .position(|(_, names, _)| names.contains(&name.as_str()));
        let target = match slot {
            Some(i) => &mut items[i],
            None => &mut other,
        };
        target.bytes += bytes;
        target.variables.push(name.clone());
    }
    if !other.variables.is_empty() {
        items.push(other);
    }
    items
}

/// A kernel's result on one model: its occupancy, or why it does not fit.
#[derive(Clone, Debug, Serialize)]
pub struct ModelResult {
    /// The model's name (`DeviceModel::name`).
    pub model: &'static str,
    /// The occupancy; `None` where the kernel does not fit the model.
    pub occupancy: Option<Occupancy>,
    /// Why the kernel does not fit (empty when it does).
    pub note: String,
}

impl ModelResult {
    /// The kernel's occupancy on `model`, or why it does not fit there.
    pub fn of(model: &DeviceModel, kernel: &KernelUse) -> Self {
        match model.occupancy(kernel) {
            Ok(o) => ModelResult {
                model: model.name,
                occupancy: Some(o),
                note: String::new(),
            },
            Err(e) => ModelResult {
                model: model.name,
                occupancy: None,
                note: e.to_string(),
            },
        }
    }
}

/// The `topocast occupancy` report: the device, the models, every pipeline's use.
#[derive(Clone, Debug, Serialize)]
pub struct PipelineReport {
    /// The Vulkan device's name.
    pub device: String,
    /// The driver's name and info string.
    pub driver: String,
    /// The device's default subgroup size.
    pub subgroup_size: u32,
    /// Smallest subgroup size the device supports.
    pub min_subgroup_size: u32,
    /// Largest subgroup size the device supports.
    pub max_subgroup_size: u32,
    /// Most shared memory one workgroup may use, in bytes.
    pub max_shared_memory_bytes: u32,
    /// Where per-pipeline register counts come from, or why there are none.
    pub registers_source: String,
    /// The multiprocessor models every pipeline is modelled on.
    pub models: Vec<DeviceModel>,
    /// Each reported pipeline with its resources and occupancies.
    pub pipelines: Vec<PipelineUse>,
}

/// Every pipeline of the build manifest at its default specialization (tc
/// and the radix sort as they are built on this device), then
/// tc's Table-1 variants, modelled on gtx280, gtx480, h100 and this device.
/// `assumed_registers` stands in for registers the driver does not report.
pub fn pipeline_report(
    ctx: &crate::gpu::Context,
    assumed_registers: Option<u32>,
) -> Result<PipelineReport> {
    use crate::render::tc::{specialization, SlabShape, TcSwitches};
    let info = ctx.info();
    let models = DeviceModel::all(info);
    // Registers come from VK_KHR_pipeline_executable_properties, enabled at
    // device creation where the driver has it (Context::new).
    let registers_source = if info.pipeline_statistics {
        "VK_KHR_pipeline_executable_properties (the statistic whose name mentions registers)"
            .to_string()
    } else if info.pipeline_executable_properties {
        "not reported: the driver has VK_KHR_pipeline_executable_properties, but this device was created without it (a host's device)".to_string()
    } else {
        "not reported by this driver (no VK_KHR_pipeline_executable_properties)".to_string()
    };
    // (name, shader, specialization) of each pipeline to report.
    type Entry = (
        String,
        &'static crate::gpu::shaders::ShaderInfo,
        Vec<(u32, u32)>,
    );
    // tc's workgroup size is a specialization constant: report it as tc builds it.
    let tc_default = specialization(
        SlabShape::default(),
        &TcSwitches::default(),
        crate::render::RenderMode::Dvr,
    );
    let mut entries: Vec<Entry> = crate::gpu::shaders::SHADERS
        .iter()
        .map(|s| {
            let spec = if s.name == "raycast/tc" {
                tc_default.to_vec()
            } else if s.name == "sort/histogram" || s.name == "sort/scatter" {
                // As the sort builds them on this device.
                crate::gpu::sort::SortShape::for_device(info)
                    .specialization()
                    .to_vec()
            } else {
                Vec::new()
            };
            (s.name.to_string(), s, spec)
        })
        .collect();
    if let Some(tc) = crate::gpu::shaders::find("raycast/tc") {
        for v in &TcSwitches::table1()[1..] {
            let spec = specialization(SlabShape::default(), v, crate::render::RenderMode::Dvr);
            entries.push((format!("raycast/{}", v.label()), tc, spec.to_vec()));
        }
    }
    let mut pipelines = Vec::new();
    for (name, shader, spec) in entries {
        let r = shader.reflect_with(&spec).map_err(Error::Unsupported)?;
        let threads = r.workgroup_size.iter().product::<u32>();
        let (statistics, reported) = if info.pipeline_statistics {
            let stage = crate::gpu::ComputeStage::with_flags(
                ctx,
                shader.name,
                &spec,
                ash::vk::PipelineCreateFlags::CAPTURE_STATISTICS_KHR,
            )?;
            let stats = stage.executable_statistics(ctx)?;
            let regs = stats
                .iter()
                .find(|(n, _)| n.to_ascii_lowercase().contains("register"))
                .map(|(_, v)| *v as u32);
            (stats, regs)
        } else {
            (Vec::new(), None)
        };
        let registers = reported.or(assumed_registers);
        let kernel = KernelUse {
            threads,
            registers,
            shared_bytes: r.shared_bytes,
        };
        let results = models.iter().map(|m| ModelResult::of(m, &kernel)).collect();
        pipelines.push(PipelineUse {
            name,
            specialization: spec,
            workgroup_size: r.workgroup_size,
            threads,
            shared_bytes: r.shared_bytes,
            shared_items: if shader.name == "raycast/tc" {
                tc_shared_items(&r.shared_variables)
            } else {
                Vec::new()
            },
            shared_variables: r.shared_variables,
            subgroup_size: info.subgroup_size,
            registers: reported,
            registers_note: match (reported, assumed_registers) {
                (Some(n), _) => format!("{n} reported by the driver"),
                (None, Some(n)) => {
                    format!("{registers_source}; the model assumes {n} (--registers)")
                }
                (None, None) => {
                    format!("{registers_source}; the model leaves registers out (an upper bound)")
                }
            },
            statistics,
            models: results,
        });
    }
    Ok(PipelineReport {
        device: info.name.clone(),
        driver: format!("{} {}", info.driver_name, info.driver_info),
        subgroup_size: info.subgroup_size,
        min_subgroup_size: info.min_subgroup_size,
        max_subgroup_size: info.max_subgroup_size,
        max_shared_memory_bytes: info.max_shared_memory_bytes,
        registers_source,
        models,
        pipelines,
    })
}

impl PipelineReport {
    /// The report as a text table: a row per pipeline, a column per model, then
    /// tc's shared memory by item.
    pub fn text(&self) -> String {
        let mut s = format!(
            "{} ({}): subgroup size {} ({}..{}), {} bytes of shared memory per workgroup\nregisters: {}\n\n",
            self.device,
            self.driver,
            self.subgroup_size,
            self.min_subgroup_size,
            self.max_subgroup_size,
            self.max_shared_memory_bytes,
            self.registers_source
        );
        let names: Vec<&str> = self.models.iter().map(|m| m.name).collect();
        s.push_str(&format!(
            "{:<34} {:>14} {:>8} {:>9}  {}\n",
            "pipeline",
            "workgroup",
            "threads",
            "shared B",
            names.iter().map(|n| format!("{n:>22}")).collect::<String>()
        ));
        for p in &self.pipelines {
            let wg = format!(
                "{}x{}x{}",
                p.workgroup_size[0], p.workgroup_size[1], p.workgroup_size[2]
            );
            let occ: String = p
                .models
                .iter()
                .map(|m| match &m.occupancy {
                    Some(o) => format!(
                        "{:>22}",
                        format!("{:.3} {}", o.occupancy, o.limited_by.name())
                    ),
                    None => format!("{:>22}", "does not fit"),
                })
                .collect();
            s.push_str(&format!(
                "{:<34} {:>14} {:>8} {:>9}  {}\n",
                p.name, wg, p.threads, p.shared_bytes, occ
            ));
        }
        if let Some(tc) = self.pipelines.iter().find(|p| p.name == "raycast/tc") {
            s.push_str(&format!(
                "\nraycast/tc shared memory, {} bytes (paper, section 7.3: about 1900 per 8x8x3 packet):\n",
                tc.shared_bytes
            ));
            for item in &tc.shared_items {
                s.push_str(&format!(
                    "  {:<58} {:>6} B{}\n",
                    item.item,
                    item.bytes,
                    item.paper_bytes
                        .map(|b| format!("  (paper: {b} B)"))
                        .unwrap_or_default()
                ));
            }
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_papers_two_configurations() {
        let gtx280 = DeviceModel::gtx280();
        let tc = gtx280
            .occupancy(&KernelUse {
                threads: 64,
                registers: Some(45),
                shared_bytes: 1900,
            })
            .unwrap();
        assert_eq!(tc.occupancy, 0.3125);
        assert_eq!(tc.limited_by, Limiter::Registers);
        let basic = gtx280
            .occupancy(&KernelUse {
                threads: 64,
                registers: Some(32),
                shared_bytes: 0,
            })
            .unwrap();
        assert_eq!(basic.occupancy, 0.5);
        assert_eq!(basic.limited_by, Limiter::Blocks);
    }

    #[test]
    fn each_resource_can_be_the_limit() {
        let h100 = DeviceModel::h100();
        let k = |threads, registers, shared_bytes| KernelUse {
            threads,
            registers: Some(registers),
            shared_bytes,
        };
        // 1024 threads: two blocks fill the 2048 threads.
        let t = h100.occupancy(&k(1024, 32, 0)).unwrap();
        assert_eq!((t.limited_by, t.occupancy), (Limiter::Threads, 1.0));
        // 100 KiB per block (+1 KiB reserved): two fit in 228 KiB.
        let s = h100.occupancy(&k(64, 32, 100 * 1024)).unwrap();
        assert_eq!(
            (s.limited_by, s.blocks_per_multiprocessor),
            (Limiter::SharedMemory, 2)
        );
        // 255 registers: 8192 per warp of 32, 8 warps in 65536, 4 blocks of 2 warps.
        let r = h100.occupancy(&k(64, 255, 0)).unwrap();
        assert_eq!(
            (r.limited_by, r.blocks_per_multiprocessor),
            (Limiter::Registers, 4)
        );
        // Unknown registers are left out.
        let u = h100
            .occupancy(&KernelUse {
                threads: 64,
                registers: None,
                shared_bytes: 0,
            })
            .unwrap();
        assert!(!u.registers_counted);
        assert_eq!(u.limited_by, Limiter::Blocks);
        assert!(h100.occupancy(&k(64, 32, 300 * 1024)).is_err());
        assert!(h100.occupancy(&k(2048, 32, 0)).is_err());
    }
}
