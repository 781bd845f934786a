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

/// Two clusters of particles, one in front of a wall the host's depth puts
/// at view depth 4.5 and one wholly behind it: with the depth, the one in
/// front renders exactly as without it and the one behind contributes
/// nothing; the depth pass agrees with its f64 twin.
#[test]
fn a_particle_behind_the_hosts_depth_contributes_nothing_and_one_in_front_does() {
    use topocast::embed::{depth_limit, EmbeddedTc, HostParticles};
    use topocast::render::{Edge, RenderSettings};
    use topocast::{Camera, ParticleSet, TransferFunction};
    let (w, h) = (64u32, 48u32);
    let h_support = 0.2f32;
    let mut pos_h = Vec::new();
    let mut value = Vec::new();
    for (centre, v) in [([-0.6f32, 0.0, 0.5], 0.2f32), ([0.6, 0.0, -1.5], 0.8)] {
        for i in 0..40 {
            let a = i as f32 * 2.399;
            let r = 0.15 * ((i as f32 + 0.5) / 40.0).sqrt();
            let z = 0.15 * (2.0 * ((i * 7) % 40) as f32 / 40.0 - 1.0);
            pos_h.push([
                centre[0] + r * a.cos(),
                centre[1] + r * a.sin(),
                centre[2] + z,
                h_support,
            ]);
            value.push(v);
        }
    }
    let host = host::Host::new().expect("host device");
    let (pos_buf, val_buf) = host::upload_particles(&host, &pos_h, &value).unwrap();
    let out = host
        .image(
            w,
            h,
            ash::vk::Format::R16G16B16A16_SFLOAT,
            ash::vk::ImageUsageFlags::STORAGE | ash::vk::ImageUsageFlags::TRANSFER_SRC,
        )
        .unwrap();
    let depth = host
        .image(
            w,
            h,
            host::DEPTH_FORMAT,
            ash::vk::ImageUsageFlags::SAMPLED
                | ash::vk::ImageUsageFlags::TRANSFER_DST
                | ash::vk::ImageUsageFlags::DEPTH_STENCIL_ATTACHMENT,
        )
        .unwrap();
    {
        let ctx = host::context(&host).unwrap();
        let set = ParticleSet {
            positions: pos_h.iter().map(|p| [p[0], p[1], p[2]]).collect(),
            support: pos_h.iter().map(|p| p[3]).collect(),
            fields: vec![("value".into(), value.clone())],
        };
        let camera = Camera {
            position: [0.0, 0.0, 4.0],
            target: [0.0, 0.0, 0.0],
            up: [0.0, 1.0, 0.0],
            fov_y_deg: 40.0,
            ortho: false,
        };
        let transfer = TransferFunction::preset("coolwarm", [0.0, 1.0]).unwrap();
        let settings =
            RenderSettings::for_particles(&set, camera, transfer, w, h).with_edge(Edge::Soft, &set);
        let mut renderer = EmbeddedTc::new(
            &ctx,
            &HostParticles {
                pos_h: pos_buf.buffer,
                value: val_buf.buffer,
                count: pos_h.len() as u32,
            },
            w,
            h,
        )
        .unwrap();
        // The wall: the depth of the point at view depth 4.5 (z = -0.5).
        let vp = host::view_projection(&settings.camera, w, h);
        let clip = vp * glam::Vec4::new(0.0, 0.0, -0.5, 1.0);
        let wall = clip.z / clip.w;
        assert!(wall > 0.0 && wall < 1.0, "{wall}");
        let (through, _) =
            host::cast_over(&host, &ctx, &mut renderer, &settings, &out, &depth, None).unwrap();
        let (walled, _) = host::cast_over(
            &host,
            &ctx,
            &mut renderer,
            &settings,
            &out,
            &depth,
            Some(&host::Opaque::Wall(wall)),
        )
        .unwrap();
        // The depth pass against its twin.
        let gpu = renderer.ray_limits(&ctx).unwrap();
        let cpu = depth_limit(
            &vec![wall; (w * h) as usize],
            w,
            h,
            vp,
            camera.position,
            1.0,
        );
        for (g, c) in gpu.iter().zip(&cpu) {
            assert!(
                (g - c).abs() <= 1e-5 * c.abs(),
                "ray limit {g} against the twin's {c}"
            );
        }
        // 4.5 on the axis, 4.5 / cos of the corner rays' angle (about 5.2) at the corners.
        let (near, far) = cpu
            .iter()
            .fold((f32::MAX, 0f32), |(a, b), c| (a.min(*c), b.max(*c)));
        assert!(
            near > 4.5 && near < 4.52 && far > 5.1 && far < 5.3,
            "the wall's distances: {near}..{far}"
        );
        // Left half: the cluster in front; right half: the one behind.
        let (mut front, mut behind) = (0, 0);
        for y in 0..h {
            for x in 0..w {
                let i = (y * w + x) as usize;
                let (t, o) = (through[i], walled[i]);
                if x < w / 2 {
                    front += (t[3] > 0.05) as usize;
                    for k in 0..4 {
                        assert!(
                            (t[k] - o[k]).abs() <= 1e-3,
                            "pixel ({x}, {y}) in front: {o:?}, without the wall {t:?}"
                        );
                    }
                } else {
                    behind += (t[3] > 0.05) as usize;
                    assert_eq!(
                        o, [0.0; 4],
                        "pixel ({x}, {y}) behind the wall: {o:?} (without it {t:?})"
                    );
                }
            }
        }
        assert!(
            front > 20 && behind > 20,
            "both clusters show without the wall: {front}, {behind} pixels"
        );
    }
    host.free_buffer(pos_buf);
    host.free_buffer(val_buf);
    host.free_image(out);
    host.free_image(depth);
    let messages = host::MESSAGES.lock().unwrap().clone();
    assert!(
        messages.is_empty(),
        "validation messages:\n{}",
        messages.join("\n")
    );
}

/// The example's composited frame (mesh, depth, rgba16f, blend) runs clean
/// under synchronization validation, and the mesh hides part of the volume.
#[test]
fn the_composited_example_runs_clean_and_its_mesh_hides_volume() {
    let report = host::run_composited(96, 72, 3000, None).expect("the composited host runs");
    assert!(
        report.pixels_hidden_by_mesh > 50,
        "{} pixels hidden",
        report.pixels_hidden_by_mesh
    );
    // The mesh stands below the ball's centre: the hidden pixels lie in the
    // lower half (a depth read upside down would hide the upper half).
    assert!(
        report.hidden_mean_row > 0.5 * 72.0,
        "hidden pixels' mean row {} of 72",
        report.hidden_mean_row
    );
    let messages = host::MESSAGES.lock().unwrap().clone();
    assert!(
        messages.is_empty(),
        "validation messages:\n{}",
        messages.join("\n")
    );
}
