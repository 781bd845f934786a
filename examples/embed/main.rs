//! A host Vulkan engine that embeds topocast: it owns the instance, device,
//! queue, its particle buffers (filled by itself) and its images; topocast
//! records the octree build and the tc raycast into the host's command
//! buffer and writes the host's image.
//!
//! - embed.png: the host rasterises an opaque floor and box with its own
//!   graphics pipeline and depth buffer; topocast ends its rays at that
//!   depth and writes linear premultiplied rgba16f, which the host blends
//!   over its mesh.
//! - embed-plain.png: topocast's sRGB output alone, compared with
//!   `topocast render` of the same particles (embed-plain.csv).
//!
//! cargo run --release --example embed [-- WIDTHxHEIGHT]

mod host;

fn main() -> std::process::ExitCode {
    let (w, h) = std::env::args()
        .nth(1)
        .and_then(|s| {
            s.split_once('x')
                .and_then(|(a, b)| Some((a.parse().ok()?, b.parse().ok()?)))
        })
        .unwrap_or((320u32, 240u32));
    let out = std::path::Path::new("embed-plain.png");
    match host::run(w, h, 20_000, Some(out)) {
        Ok(r) => {
            let messages = host::MESSAGES.lock().map(|m| m.len()).unwrap_or(0);
            println!(
                "{}: {} particles, {w}x{h}, written by topocast into the host's image -> {} ({} recording(s), {} bytes of topocast's own GPU memory)",
                r.device, r.particles, out.display(), r.attempts, r.topocast_bytes
            );
            println!(
                "largest channel difference from topocast's own render of the same particles and camera: {}/255 ({} validation messages)",
                r.max_difference, messages
            );
            println!("compare: topocast render --input embed-plain.csv --field value --method tc --size {w}x{h} --out render.png");
            if r.max_difference > 1 || messages > 0 {
                return std::process::ExitCode::FAILURE;
            }
        }
        Err(e) => {
            eprintln!("error: {e}");
            return std::process::ExitCode::FAILURE;
        }
    }
    let composited = std::path::Path::new("embed.png");
    match host::run_composited(w, h, 20_000, Some(composited)) {
        Ok(r) => {
            let messages = host::MESSAGES.lock().map(|m| m.len()).unwrap_or(0);
            println!(
                "{}: the host's floor and box with depth, {} particles cast up to that depth and blended over them -> {} ({} pixels hidden by the mesh, {} validation messages)",
                r.device, r.particles, composited.display(), r.pixels_hidden_by_mesh, messages
            );
            if messages > 0 {
                return std::process::ExitCode::FAILURE;
            }
            std::process::ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: {e}");
            std::process::ExitCode::FAILURE
        }
    }
}
