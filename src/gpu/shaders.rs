//! The shader manifest written by build.rs: every `glsl/**/*.comp`, compiled,
//! with what reflection found in its SPIR-V.

/// What a descriptor binding holds (reflected).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
pub enum BindingKind {
    StorageBuffer,
    UniformBuffer,
    StorageImage,
    SampledImage,
    /// `samplerBuffer` / `textureBuffer`: a uniform texel buffer, bound
    /// through the buffer's texel view ([`crate::gpu::Buffer::with_texel_format`]).
    UniformTexelBuffer,
    Other,
}

#[derive(Debug, serde::Serialize)]
pub struct BindingInfo {
    pub set: u32,
    pub binding: u32,
    pub kind: BindingKind,
    pub name: &'static str,
}

#[derive(Debug, serde::Serialize)]
pub struct ShaderInfo {
    /// Path under `glsl/` without `.comp`, e.g. `raycast/basic`.
    pub name: &'static str,
    #[serde(skip)]
    pub spirv: &'static [u8],
    pub workgroup_size: [u32; 3],
    pub bindings: &'static [BindingInfo],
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

pub fn find(name: &str) -> Option<&'static ShaderInfo> {
    SHADERS.iter().find(|s| s.name == name)
}

/// The manifest as JSON, as build.rs wrote it.
pub const MANIFEST_JSON: &str = include_str!(concat!(env!("OUT_DIR"), "/shader_manifest.json"));
