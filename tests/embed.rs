//! The embedding example's host (examples/embed/host.rs): its own instance,
//! device, queue, buffers and image; topocast records into its command buffer.

#[path = "../examples/embed/host.rs"]
mod host;

#[test]
fn a_host_engine_gets_the_same_image_as_topocast_render() {
    let report = host::run(64, 48, 3000, None).expect("the embedding host runs");
    assert!(
        report.max_difference <= 1,
        "{} / 255 from topocast's own render",
        report.max_difference
    );
    assert_eq!(report.attempts, 1);
    let messages = host::MESSAGES.lock().unwrap().clone();
    assert!(
        messages.is_empty(),
        "validation messages:\n{}",
        messages.join("\n")
    );
}
