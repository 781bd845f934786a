//! Shared test helpers: a validated GPU context and image dumps for failures.
#![allow(dead_code)]

use topocast::gpu::{ContextOptions, Validation};
use topocast::{Context, Image};

/// A context with validation on whenever the layer is installed (and
/// synchronization validation when TOPOCAST_VALIDATION=sync).
pub fn gpu() -> Context {
    let validation = match std::env::var("TOPOCAST_VALIDATION").as_deref() {
        Ok("sync") => Validation::SyncIfAvailable,
        Ok("0") | Ok("off") => Validation::Off,
        _ => Validation::IfAvailable,
    };
    let ctx = Context::with_options(ContextOptions {
        validation,
        adapter: None,
    })
    .expect("a Vulkan device (lavapipe: apt-get install mesa-vulkan-drivers)");
    // The test command installs the layer; a run without it would hide errors.
    if validation != Validation::Off && std::env::var_os("TOPOCAST_ALLOW_NO_VALIDATION").is_none() {
        assert!(
            ctx.validation_enabled(),
            "VK_LAYER_KHRONOS_validation is not installed (apt-get install vulkan-validationlayers), \
             or set TOPOCAST_ALLOW_NO_VALIDATION=1 to run without it"
        );
    }
    ctx
}

/// Fails the test if the validation layer reported anything.
pub fn assert_validation_clean(ctx: &Context) {
    let messages = ctx.validation_messages();
    assert!(
        messages.is_empty(),
        "{} validation message(s):\n{}",
        messages.len(),
        messages.join("\n")
    );
}

/// Writes an image to target-independent `tests/failures/` for a person to inspect.
pub fn keep_image(name: &str, image: &Image) {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/failures");
    let _ = std::fs::create_dir_all(&dir);
    let _ = image.save_png(&dir.join(format!("{name}.png")));
}
