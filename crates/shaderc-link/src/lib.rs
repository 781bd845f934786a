//! Link support for the `shaderc` crate on systems that ship shaderc as static
//! libraries, Debian and Ubuntu among them.
//!
//! `shaderc-sys` (with `prefer-static-linking`) links `libshaderc_combined.a`
//! from the first library folder it finds. Upstream's "combined" archive holds
//! glslang and SPIRV-Tools; Debian's holds only shaderc, and leaves glslang and
//! SPIRV-Tools to `glslang-dev` and `spirv-tools`. This crate's build script
//! finds the same folder the same way, looks inside the archive, and names the
//! missing libraries, which rustc places after every Rust crate on the link
//! line. Where no system shaderc is found it names nothing and `shaderc-sys`
//! builds glslang from source.
//!
//! A crate that uses `shaderc` must also reference [`GLSLANG`] (for example
//! print it), otherwise rustc does not link this crate at all.

/// Where the linked glslang comes from: `system static libraries in DIR`,
/// `combined archive DIR/libshaderc_combined.a`, `system shared library in
/// DIR`, or `built from source`.
pub const GLSLANG: &str = env!("SHADERC_LINK_GLSLANG");
