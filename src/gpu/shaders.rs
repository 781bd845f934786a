//! The shader manifest written by build.rs: every `glsl/**/*.comp`, compiled,
//! with what reflection found in its SPIR-V.

/// What a descriptor binding holds (reflected).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
pub enum BindingKind {
    /// A storage buffer (`buffer` block).
    StorageBuffer,
    /// A uniform buffer (`uniform` block).
    UniformBuffer,
    /// A storage image (written or read with `imageStore` / `imageLoad`).
    StorageImage,
    /// A sampled image or combined image sampler that is not a texel buffer.
    SampledImage,
    /// `samplerBuffer` / `textureBuffer`: a uniform texel buffer, bound
    /// through the buffer's texel view ([`crate::gpu::Buffer::with_texel_format`]).
    UniformTexelBuffer,
    /// Anything else reflection does not classify.
    Other,
}

/// One descriptor binding of a compiled shader, as build.rs reflected it.
#[derive(Debug, serde::Serialize)]
pub struct BindingInfo {
    /// Descriptor set index (`layout(set = ...)`).
    pub set: u32,
    /// Binding number within the set (`layout(binding = ...)`).
    pub binding: u32,
    /// What kind of descriptor the binding takes.
    pub kind: BindingKind,
    /// Variable name, or the block type's name for a block without an instance name.
    pub name: &'static str,
}

/// One compiled compute shader of the manifest: its SPIR-V and reflected interface.
#[derive(Debug, serde::Serialize)]
pub struct ShaderInfo {
    /// Path under `glsl/` without `.comp`, e.g. `raycast/basic`.
    pub name: &'static str,
    /// The SPIR-V module, little-endian bytes (see [`ShaderInfo::words`]).
    #[serde(skip)]
    pub spirv: &'static [u8],
    /// `local_size_x/y/z` at the default specialization constants.
    pub workgroup_size: [u32; 3],
    /// Descriptor bindings, sorted by set then binding.
    pub bindings: &'static [BindingInfo],
    /// Size of the push-constant block in bytes (0 when there is none).
    pub push_constant_bytes: u32,
    /// Bytes of `shared` variables at the default specialization constants.
    pub shared_bytes: u32,
    /// (SpecId, default value).
    pub spec_constants: &'static [(u32, u32)],
}

impl ShaderInfo {
    /// The SPIR-V as 32-bit words.
    pub fn words(&self) -> Vec<u32> {
        self.spirv
            .chunks_exact(4)
            .map(|c| u32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect()
    }

    /// Re-reflects the SPIR-V under other specialization constants (the
    /// shared-memory bytes of a variant, for example).
    pub fn reflect_with(
        &self,
        spec: &[(u32, u32)],
    ) -> Result<crate::gpu::reflect::Reflection, String> {
        crate::gpu::reflect::reflect(&self.words(), spec)
    }
}

include!(concat!(env!("OUT_DIR"), "/shader_manifest.rs"));

/// The manifest entry for `name` (path under `glsl/` without `.comp`), if built.
pub fn find(name: &str) -> Option<&'static ShaderInfo> {
    SHADERS.iter().find(|s| s.name == name)
}

/// The manifest as JSON, as build.rs wrote it.
pub const MANIFEST_JSON: &str = include_str!(concat!(env!("OUT_DIR"), "/shader_manifest.json"));
