//! SPIR-V reflection: workgroup size, descriptor bindings, push-constant bytes,
//! shared-memory bytes, specialization constants and the layout of named structs.
//!
//! This file is compiled twice: by `build.rs` (through `#[path]`) to write the
//! shader manifest, and into the library, so that the occupancy report and the
//! layout tests can re-evaluate a shader under other specialization constants.
//! It depends on nothing but `rspirv` and `std`.

use rspirv::dr::{Instruction, Module, Operand};
use rspirv::spirv::{BuiltIn, Decoration, ExecutionMode, Op, StorageClass};
use std::collections::HashMap;

/// What a descriptor binding holds.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ReflectedBindingKind {
    /// A storage buffer (`buffer` block, or a `BufferBlock` uniform in old SPIR-V).
    StorageBuffer,
    /// A uniform buffer (`uniform` block).
    UniformBuffer,
    /// A storage image (`image2D` and the like: an image that is not sampled).
    StorageImage,
    /// A sampled image or combined image sampler that is not a texel buffer.
    SampledImage,
    /// `samplerBuffer` / `textureBuffer`: a uniform texel buffer.
    UniformTexelBuffer,
    /// Anything else (samplers, acceleration structures, ...).
    Other,
}

/// One descriptor binding a shader declares.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ReflectedBinding {
    /// Descriptor set index (`layout(set = ...)`).
    pub set: u32,
    /// Binding number within the set (`layout(binding = ...)`).
    pub binding: u32,
    /// What kind of descriptor the binding takes.
    pub kind: ReflectedBindingKind,
    /// Variable name, or the block type's name for a block without an instance name;
    /// empty when the SPIR-V carries no names.
    pub name: String,
}

/// A struct with explicit member offsets (a buffer or push-constant block, or a
/// struct used inside one), as GLSL laid it out.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ReflectedStruct {
    /// The struct's GLSL type name.
    pub name: String,
    /// Bytes one element takes in an array (the array stride) or, if it is never
    /// an array element, the end of its last member.
    pub size: u32,
    /// Each member's name and byte offset, sorted by offset.
    pub members: Vec<(String, u32)>,
}

/// Everything topocast reads from one compute shader module.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Reflection {
    /// Name of the module's first entry point (`main` when unnamed).
    pub entry_point: String,
    /// `local_size_x/y/z`, with spec-constant sizes (`local_size_x_id`) evaluated.
    pub workgroup_size: [u32; 3],
    /// Descriptor bindings, sorted by set then binding.
    pub bindings: Vec<ReflectedBinding>,
    /// Size of the push-constant block in bytes (0 when there is none).
    pub push_constant_bytes: u32,
    /// Total bytes of `shared` (Workgroup storage class) variables per workgroup.
    pub shared_bytes: u32,
    /// Each `shared` variable's name and bytes, in declaration order (they sum to `shared_bytes`).
    pub shared_variables: Vec<(String, u32)>,
    /// (SpecId, default value as the raw 32-bit word).
    pub spec_constants: Vec<(u32, u32)>,
    /// Named structs with explicit member offsets, sorted and deduplicated by name.
    pub structs: Vec<ReflectedStruct>,
}

struct Ctx<'a> {
    defs: HashMap<u32, &'a Instruction>,
    decorations: HashMap<u32, Vec<(Decoration, Vec<u32>)>>,
    member_offsets: HashMap<u32, Vec<(u32, u32)>>,
    names: HashMap<u32, String>,
    member_names: HashMap<(u32, u32), String>,
    spec_overrides: &'a [(u32, u32)],
}

fn literal(op: &Operand) -> Option<u32> {
    match op {
        Operand::LiteralBit32(v) => Some(*v),
        _ => None,
    }
}

fn id_ref(op: &Operand) -> Option<u32> {
    match op {
        Operand::IdRef(v) => Some(*v),
        _ => None,
    }
}

impl<'a> Ctx<'a> {
    fn decoration(&self, id: u32, which: Decoration) -> Option<&[u32]> {
        self.decorations
            .get(&id)?
            .iter()
            .find(|(d, _)| *d == which)
            .map(|(_, v)| v.as_slice())
    }

    /// Value of an integer constant, spec constant or spec-constant expression.
    fn constant(&self, id: u32, depth: u32) -> Result<u64, String> {
        if depth > 64 {
            return Err(format!("constant %{id} nests too deeply"));
        }
        let inst = self
            .defs
            .get(&id)
            .ok_or_else(|| format!("constant %{id} is not defined"))?;
        match inst.class.opcode {
            Op::Constant => Ok(inst.operands.first().and_then(literal).unwrap_or(0) as u64),
            Op::SpecConstant => {
                if let Some(spec_id) = self
                    .decoration(id, Decoration::SpecId)
                    .and_then(|v| v.first())
                {
                    if let Some((_, v)) = self.spec_overrides.iter().find(|(s, _)| s == spec_id) {
                        return Ok(*v as u64);
                    }
                }
                Ok(inst.operands.first().and_then(literal).unwrap_or(0) as u64)
            }
            Op::SpecConstantOp => {
                let op = match inst.operands.first() {
                    Some(Operand::LiteralSpecConstantOpInteger(op)) => *op,
                    _ => return Err(format!("spec-constant op %{id} has no opcode")),
                };
                let args: Vec<u64> = inst.operands[1..]
                    .iter()
                    .filter_map(id_ref)
                    .map(|a| self.constant(a, depth + 1))
                    .collect::<Result<_, _>>()?;
                let a = |i: usize| args.get(i).copied().unwrap_or(0);
                Ok(match op {
                    Op::IAdd => a(0).wrapping_add(a(1)),
                    Op::ISub => a(0).wrapping_sub(a(1)),
                    Op::IMul => a(0).wrapping_mul(a(1)),
                    Op::UDiv | Op::SDiv => a(0).checked_div(a(1)).unwrap_or(0),
                    Op::UMod | Op::SMod | Op::SRem => a(0).checked_rem(a(1)).unwrap_or(0),
                    Op::ShiftLeftLogical => a(0) << (a(1) & 63),
                    Op::ShiftRightLogical => a(0) >> (a(1) & 63),
                    Op::UConvert | Op::SConvert => a(0),
                    other => return Err(format!("spec-constant op {other:?} is not supported")),
                })
            }
            other => Err(format!("%{id} is a {other:?}, not an integer constant")),
        }
    }

    /// Bytes a value of this type occupies (explicit strides/offsets where
    /// decorated, natural packing otherwise).
    fn type_size(&self, id: u32, depth: u32) -> Result<u64, String> {
        if depth > 64 {
            return Err(format!("type %{id} nests too deeply"));
        }
        let inst = self
            .defs
            .get(&id)
            .ok_or_else(|| format!("type %{id} is not defined"))?;
        let operand_id = |i: usize| inst.operands.get(i).and_then(id_ref).unwrap_or(0);
        Ok(match inst.class.opcode {
            Op::TypeBool => 4,
            Op::TypeInt | Op::TypeFloat => {
                (inst.operands.first().and_then(literal).unwrap_or(32) / 8) as u64
            }
            Op::TypeVector | Op::TypeMatrix => {
                let count = inst.operands.get(1).and_then(literal).unwrap_or(1) as u64;
                count * self.type_size(operand_id(0), depth + 1)?
            }
            Op::TypeArray => {
                let len = self.constant(operand_id(1), depth + 1)?;
                let stride = match self
                    .decoration(id, Decoration::ArrayStride)
                    .and_then(|v| v.first())
                {
                    Some(s) => *s as u64,
                    None => self.type_size(operand_id(0), depth + 1)?,
                };
                len * stride
            }
            Op::TypeRuntimeArray => 0,
            Op::TypeStruct => {
                let members: Vec<u32> = inst.operands.iter().filter_map(id_ref).collect();
                let offsets = self.member_offsets.get(&id);
                let mut end = 0u64;
                let mut packed = 0u64;
                for (i, m) in members.iter().enumerate() {
                    let size = self.type_size(*m, depth + 1)?;
                    match offsets.and_then(|o| o.iter().find(|(mi, _)| *mi == i as u32)) {
                        Some((_, off)) => end = end.max(*off as u64 + size),
                        None => packed += size,
                    }
                }
                end.max(packed)
            }
            Op::TypePointer => 8,
            other => return Err(format!("cannot size a {other:?}")),
        })
    }

    fn pointee(&self, pointer_type: u32) -> Option<u32> {
        let inst = self.defs.get(&pointer_type)?;
        if inst.class.opcode != Op::TypePointer {
            return None;
        }
        inst.operands.get(1).and_then(id_ref)
    }
}

/// Reflect a SPIR-V module. `spec_overrides` replaces the default of the
/// specialization constants it names, as `VkSpecializationInfo` would.
pub fn reflect(words: &[u32], spec_overrides: &[(u32, u32)]) -> Result<Reflection, String> {
    let module: Module =
        rspirv::dr::load_words(words).map_err(|e| format!("invalid SPIR-V: {e}"))?;
    let mut ctx = Ctx {
        defs: HashMap::new(),
        decorations: HashMap::new(),
        member_offsets: HashMap::new(),
        names: HashMap::new(),
        member_names: HashMap::new(),
        spec_overrides,
    };
    for inst in module.types_global_values.iter() {
        if let Some(id) = inst.result_id {
            ctx.defs.insert(id, inst);
        }
    }
    for inst in module.debug_names.iter() {
        match inst.class.opcode {
            Op::Name => {
                if let (Some(id), Some(Operand::LiteralString(s))) =
                    (inst.operands.first().and_then(id_ref), inst.operands.get(1))
                {
                    ctx.names.insert(id, s.clone());
                }
            }
            Op::MemberName => {
                if let (Some(id), Some(m), Some(Operand::LiteralString(s))) = (
                    inst.operands.first().and_then(id_ref),
                    inst.operands.get(1).and_then(literal),
                    inst.operands.get(2),
                ) {
                    ctx.member_names.insert((id, m), s.clone());
                }
            }
            _ => {}
        }
    }
    for inst in module.annotations.iter() {
        match inst.class.opcode {
            Op::Decorate => {
                let (Some(target), Some(Operand::Decoration(d))) =
                    (inst.operands.first().and_then(id_ref), inst.operands.get(1))
                else {
                    continue;
                };
                let mut values: Vec<u32> = inst.operands[2..].iter().filter_map(literal).collect();
                if let Some(Operand::BuiltIn(b)) = inst.operands.get(2) {
                    values.push(*b as u32);
                }
                ctx.decorations
                    .entry(target)
                    .or_default()
                    .push((*d, values));
            }
            Op::MemberDecorate => {
                if let (
                    Some(target),
                    Some(member),
                    Some(Operand::Decoration(Decoration::Offset)),
                    Some(off),
                ) = (
                    inst.operands.first().and_then(id_ref),
                    inst.operands.get(1).and_then(literal),
                    inst.operands.get(2),
                    inst.operands.get(3).and_then(literal),
                ) {
                    ctx.member_offsets
                        .entry(target)
                        .or_default()
                        .push((member, off));
                }
            }
            _ => {}
        }
    }

    let entry = module
        .entry_points
        .first()
        .ok_or_else(|| "module has no entry point".to_string())?;
    let entry_point = match entry.operands.get(2) {
        Some(Operand::LiteralString(s)) => s.clone(),
        _ => "main".to_string(),
    };

    let mut workgroup_size = [1u32; 3];
    for inst in module.execution_modes.iter() {
        if let Some(Operand::ExecutionMode(ExecutionMode::LocalSize)) = inst.operands.get(1) {
            for (i, slot) in workgroup_size.iter_mut().enumerate() {
                *slot = inst.operands.get(2 + i).and_then(literal).unwrap_or(1);
            }
        }
    }
    // A WorkgroupSize built-in (local_size_x_id = ...) overrides the literal.
    for inst in module.types_global_values.iter() {
        let Some(id) = inst.result_id else { continue };
        let is_wg = ctx
            .decoration(id, Decoration::BuiltIn)
            .map(|v| v.first() == Some(&(BuiltIn::WorkgroupSize as u32)))
            .unwrap_or(false);
        if is_wg
            && matches!(
                inst.class.opcode,
                Op::SpecConstantComposite | Op::ConstantComposite
            )
        {
            for (i, c) in inst.operands.iter().filter_map(id_ref).take(3).enumerate() {
                workgroup_size[i] = ctx.constant(c, 0)? as u32;
            }
        }
    }

    let mut bindings = Vec::new();
    let mut push_constant_bytes = 0u32;
    let mut shared_bytes = 0u64;
    let mut shared_variables = Vec::new();
    let mut spec_constants = Vec::new();
    for inst in module.types_global_values.iter() {
        let Some(id) = inst.result_id else { continue };
        match inst.class.opcode {
            Op::SpecConstant | Op::SpecConstantTrue | Op::SpecConstantFalse => {
                if let Some(spec_id) = ctx
                    .decoration(id, Decoration::SpecId)
                    .and_then(|v| v.first())
                {
                    let default = inst.operands.first().and_then(literal).unwrap_or(0);
                    spec_constants.push((*spec_id, default));
                }
            }
            Op::Variable => {
                let Some(Operand::StorageClass(class)) = inst.operands.first() else {
                    continue;
                };
                let pointee = inst.result_type.and_then(|t| ctx.pointee(t)).unwrap_or(0);
                match class {
                    StorageClass::Workgroup => {
                        let bytes = ctx.type_size(pointee, 0)?;
                        shared_bytes += bytes;
                        let name = ctx
                            .names
                            .get(&id)
                            .cloned()
                            .unwrap_or_else(|| format!("%{id}"));
                        shared_variables.push((name, bytes as u32));
                    }
                    StorageClass::PushConstant => {
                        push_constant_bytes = ctx.type_size(pointee, 0)? as u32
                    }
                    StorageClass::StorageBuffer
                    | StorageClass::Uniform
                    | StorageClass::UniformConstant => {
                        let set = ctx
                            .decoration(id, Decoration::DescriptorSet)
                            .and_then(|v| v.first().copied());
                        let binding = ctx
                            .decoration(id, Decoration::Binding)
                            .and_then(|v| v.first().copied());
                        let (Some(set), Some(binding)) = (set, binding) else {
                            continue;
                        };
                        let mut ty = pointee;
                        while let Some(t) = ctx.defs.get(&ty) {
                            if matches!(t.class.opcode, Op::TypeArray | Op::TypeRuntimeArray) {
                                ty = t.operands.first().and_then(id_ref).unwrap_or(0);
                            } else {
                                break;
                            }
                        }
                        let ty_op = ctx.defs.get(&ty).map(|t| t.class.opcode);
                        let kind = match (class, ty_op) {
                            (StorageClass::StorageBuffer, _) => ReflectedBindingKind::StorageBuffer,
                            (StorageClass::Uniform, _) => {
                                if ctx.decoration(ty, Decoration::BufferBlock).is_some() {
                                    ReflectedBindingKind::StorageBuffer
                                } else {
                                    ReflectedBindingKind::UniformBuffer
                                }
                            }
                            (_, Some(Op::TypeImage)) => {
                                let operands = &ctx.defs[&ty].operands;
                                let dim_buffer = matches!(
                                    operands.get(1),
                                    Some(rspirv::dr::Operand::Dim(rspirv::spirv::Dim::DimBuffer))
                                );
                                let sampled = operands.get(5).and_then(literal).unwrap_or(0);
                                match (sampled, dim_buffer) {
                                    (2, _) => ReflectedBindingKind::StorageImage,
                                    (_, true) => ReflectedBindingKind::UniformTexelBuffer,
                                    _ => ReflectedBindingKind::SampledImage,
                                }
                            }
                            (_, Some(Op::TypeSampledImage)) => {
                                // The image type it samples: a buffer dimension is a texel buffer.
                                let image =
                                    ctx.defs[&ty].operands.first().and_then(id_ref).unwrap_or(0);
                                let dim_buffer = ctx.defs.get(&image).is_some_and(|i| {
                                    matches!(
                                        i.operands.get(1),
                                        Some(rspirv::dr::Operand::Dim(
                                            rspirv::spirv::Dim::DimBuffer
                                        ))
                                    )
                                });
                                if dim_buffer {
                                    ReflectedBindingKind::UniformTexelBuffer
                                } else {
                                    ReflectedBindingKind::SampledImage
                                }
                            }
                            _ => ReflectedBindingKind::Other,
                        };
                        // Blocks without an instance name are known by their block type's name.
                        let name = ctx
                            .names
                            .get(&id)
                            .filter(|n| !n.is_empty())
                            .or_else(|| ctx.names.get(&ty))
                            .cloned()
                            .unwrap_or_default();
                        bindings.push(ReflectedBinding {
                            set,
                            binding,
                            kind,
                            name,
                        });
                    }
                    _ => {}
                }
            }
            _ => {}
        }
    }
    bindings.sort_by_key(|b| (b.set, b.binding));
    spec_constants.sort();

    // Named structs with explicit offsets, for the Rust/GLSL layout test.
    let mut strides: HashMap<u32, u32> = HashMap::new();
    for inst in module.types_global_values.iter() {
        if matches!(inst.class.opcode, Op::TypeArray | Op::TypeRuntimeArray) {
            if let (Some(id), Some(elem)) = (inst.result_id, inst.operands.first().and_then(id_ref))
            {
                if let Some(s) = ctx
                    .decoration(id, Decoration::ArrayStride)
                    .and_then(|v| v.first())
                {
                    strides.insert(elem, *s);
                }
            }
        }
    }
    let mut structs = Vec::new();
    for (id, offsets) in ctx.member_offsets.iter() {
        let Some(name) = ctx.names.get(id) else {
            continue;
        };
        let mut members: Vec<(String, u32)> = offsets
            .iter()
            .map(|(m, off)| {
                (
                    ctx.member_names
                        .get(&(*id, *m))
                        .cloned()
                        .unwrap_or_default(),
                    *off,
                )
            })
            .collect();
        members.sort_by_key(|(_, off)| *off);
        let size = match strides.get(id) {
            Some(s) => *s,
            None => ctx.type_size(*id, 0)? as u32,
        };
        structs.push(ReflectedStruct {
            name: name.clone(),
            size,
            members,
        });
    }
    structs.sort_by(|a, b| a.name.cmp(&b.name));
    structs.dedup_by(|a, b| a.name == b.name);

    Ok(Reflection {
        entry_point,
        workgroup_size,
        bindings,
        push_constant_bytes,
        shared_bytes: shared_bytes as u32,
        shared_variables,
        spec_constants,
        structs,
    })
}
