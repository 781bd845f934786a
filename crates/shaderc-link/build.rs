//! Decides, the way shaderc-sys 0.10 decides, which shaderc library the
//! `shaderc` crate will link, and names the glslang and SPIRV-Tools static
//! libraries that a Debian-style `libshaderc_combined.a` leaves out.
//!
//! shaderc-sys's order (without `build-from-source`, with
//! `prefer-static-linking`): `SHADERC_LIB_DIR`, then `$VULKAN_SDK/lib`, then
//! the folder pkg-config gives for `shaderc`, then the system's library folder;
//! in that folder `libshaderc_combined.a` before `libshaderc.so`; with none of
//! them it builds from source. Setting `SHADERC_LIB_DIR` to a folder that does
//! not exist forces the source build.

use std::path::{Path, PathBuf};

/// The static libraries Debian's glslang-dev and spirv-tools install, in link
/// order (each before the libraries it uses).
const GLSLANG_LIBS: &[&str] = &[
    "SPIRV",
    "glslang-default-resource-limits",
    "glslang",
    "MachineIndependent",
    "OSDependent",
    "GenericCodeGen",
    "OGLCompiler",
    "HLSL",
    "SPIRV-Tools-opt",
    "SPIRV-Tools",
];

fn main() {
    for var in ["SHADERC_LIB_DIR", "VULKAN_SDK", "PKG_CONFIG_PATH"] {
        println!("cargo:rerun-if-env-changed={var}");
    }
    let origin = decide();
    println!("cargo:rustc-env=SHADERC_LINK_GLSLANG={origin}");
    println!("cargo:warning=glslang: {origin}");
}

fn decide() -> String {
    let target_os = std::env::var("CARGO_CFG_TARGET_OS").unwrap_or_default();
    let Some(dir) = search_dir(&target_os) else {
        return "built from source (no system shaderc found; 15-30 minutes on 2 cores, once per target dir)".into();
    };
    let combined = dir.join(if target_os == "windows" {
        "shaderc_combined.lib"
    } else {
        "libshaderc_combined.a"
    });
    if !combined.is_file() {
        let shared = ["shaderc", "shaderc_shared"].iter().any(|n| {
            dir.join(format!(
                "{}{n}{}",
                std::env::consts::DLL_PREFIX,
                std::env::consts::DLL_SUFFIX
            ))
            .exists()
        });
        return if shared {
            format!("system shared library in {}", dir.display())
        } else {
            "built from source (no shaderc library in the system's folder; 15-30 minutes on 2 cores, once per target dir)".into()
        };
    }
    println!("cargo:rerun-if-changed={}", combined.display());
    if archive_holds_glslang(&combined) {
        return format!("combined archive {}", combined.display());
    }
    let missing: Vec<&str> = GLSLANG_LIBS
        .iter()
        .copied()
        .filter(|name| !dir.join(format!("lib{name}.a")).is_file())
        .collect();
    if !missing.is_empty() {
        panic!(
            "{} has no glslang in it, and {} lacks {}: install them (Debian, Ubuntu: \
             `apt-get install glslang-dev spirv-tools`), or build glslang from source with \
             SHADERC_LIB_DIR=/nonexistent",
            combined.display(),
            dir.display(),
            missing.iter().map(|m| format!("lib{m}.a")).collect::<Vec<_>>().join(", ")
        );
    }
    println!("cargo:rustc-link-search=native={}", dir.display());
    // `-bundle`: rustc passes these to the linker after every Rust crate, so
    // they come after shaderc-sys and its libshaderc_combined.a, whichever
    // order the crates are linked in.
    for name in GLSLANG_LIBS {
        println!("cargo:rustc-link-lib=static:-bundle={name}");
    }
    if target_os == "linux" || target_os == "android" {
        println!("cargo:rustc-link-lib=dylib=stdc++");
        println!("cargo:rustc-link-lib=dylib=pthread");
    }
    format!("system static libraries in {} (no glslang build)", dir.display())
}

/// The folder shaderc-sys 0.10 searches, found the way it finds it.
fn search_dir(target_os: &str) -> Option<PathBuf> {
    if let Ok(dir) = std::env::var("SHADERC_LIB_DIR") {
        // shaderc-sys builds from source when this cannot be canonicalised.
        return std::fs::canonicalize(dir).ok();
    }
    if let Ok(sdk) = std::env::var("VULKAN_SDK") {
        return std::fs::canonicalize(Path::new(&sdk).join("lib")).ok();
    }
    if let Some(dir) = pkg_config_libdir() {
        return std::fs::canonicalize(dir).ok();
    }
    let dir = match target_os {
        "macos" => PathBuf::from("/usr/local/lib/"),
        "linux" => {
            let arch = match std::env::var("CARGO_CFG_TARGET_ARCH").unwrap_or_default() {
                a if a == "x86" => "i386".to_string(),
                a => a,
            };
            let debian = PathBuf::from(format!("/usr/lib/{arch}-linux-gnu/"));
            if debian.exists() {
                debian
            } else if arch == "x86_64" && Path::new("/usr/lib64/").exists() {
                PathBuf::from("/usr/lib64/")
            } else {
                PathBuf::from("/usr/lib/")
            }
        }
        _ => return None,
    };
    std::fs::canonicalize(dir).ok()
}

/// The first `-L` folder of `pkg-config --libs shaderc`, as the pkg-config
/// crate gives shaderc-sys (None where pkg-config or shaderc.pc is absent).
fn pkg_config_libdir() -> Option<PathBuf> {
    let out = std::process::Command::new(std::env::var("PKG_CONFIG").unwrap_or("pkg-config".into()))
        .args(["--libs", "shaderc"])
        .output()
        .ok()
        .filter(|o| o.status.success())?;
    String::from_utf8_lossy(&out.stdout)
        .split_whitespace()
        .find_map(|flag| flag.strip_prefix("-L").map(PathBuf::from))
        .or_else(|| {
            // A .pc in the default path gives no -L; pkg-config's libdir is it.
            let out = std::process::Command::new("pkg-config")
                .args(["--variable=libdir", "shaderc"])
                .output()
                .ok()
                .filter(|o| o.status.success())?;
            let dir = String::from_utf8_lossy(&out.stdout).trim().to_string();
            (!dir.is_empty()).then(|| PathBuf::from(dir))
        })
}

/// Whether a static archive defines glslang's own code (upstream's combined
/// archive does, Debian's only calls it): looks for `glslang::TShader`'s
/// constructor among the defined symbols that a GNU archive's index lists.
/// An archive without a GNU index (BSD, MSVC) is taken to be upstream's.
fn archive_holds_glslang(archive: &Path) -> bool {
    let Ok(bytes) = std::fs::read(archive) else {
        return true;
    };
    match gnu_archive_index(&bytes) {
        Some(names) => names.split(|&b| b == 0).any(|name| name.starts_with(b"_ZN7glslang7TShaderC")),
        None => true,
    }
}

/// The symbol names of a GNU archive's index (its first member, `/` or
/// `/SYM64/`): a count, that many offsets, then the NUL-separated names.
fn gnu_archive_index(bytes: &[u8]) -> Option<&[u8]> {
    let header = bytes.strip_prefix(b"!<arch>\n")?.get(..60)?;
    let name = std::str::from_utf8(&header[..16]).ok()?.trim_end();
    let width = match name {
        "/" => 4,
        "/SYM64/" => 8,
        _ => return None,
    };
    let size: usize = std::str::from_utf8(&header[48..58]).ok()?.trim().parse().ok()?;
    let body = bytes.get(8 + 60..8 + 60 + size)?;
    let mut count = 0usize;
    for &b in body.get(..width)? {
        count = count.checked_mul(256)? + b as usize;
    }
    body.get(width.checked_mul(count.checked_add(1)?)?..)
}
