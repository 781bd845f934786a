//! The GPU octree against its CPU twin, stage by stage, and the field through
//! the octree against the f64 reference.

mod common;

use std::collections::BTreeSet;
use topocast::gpu::types::{Bounds, OctreeNode, OctreeParams};
use topocast::octree::{self, counter, cpu, Capacities, Octree, OctreePipelines, NONE};
use topocast::render::reference::ReferenceField;
use topocast::{sim::scenes, Context, Interpolant, Kernel, ParticleSet};

fn read<T: bytemuck::Pod>(ctx: &Context, b: &topocast::gpu::Buffer, n: usize) -> Vec<T> {
    ctx.read_pod::<T>(b, n).unwrap()
}

fn pos_h(set: &ParticleSet) -> Vec<[f32; 4]> {
    set.positions
        .iter()
        .zip(&set.support)
        .map(|(p, h)| [p[0], p[1], p[2], *h])
        .collect()
}

/// Builds on the GPU and checks every stage against the CPU twin.
fn check_against_twin(
    name: &str,
    ctx: &Context,
    pipelines: &OctreePipelines,
    set: &ParticleSet,
    field: &[f32],
    max_depth: u32,
) {
    let built = octree::build_for(ctx, pipelines, set, field, max_depth).unwrap();
    let tree = &built.tree;
    let counters: Vec<u32> = tree.read_counters(ctx).unwrap();
    let params: OctreeParams = tree.read_params(ctx).unwrap();
    let ph = pos_h(set);

    // Stage 1: bounds and frame.
    let bounds: Bounds = read(ctx, &tree.bounds, 1)[0];
    assert_eq!(
        bounds,
        topocast::gpu::bounds::bounds_reduce(&ph),
        "{name}: bounds"
    );
    assert_eq!(
        params,
        cpu::octree_setup(&bounds, max_depth, set.len() as u32),
        "{name}: octree frame"
    );

    let mass = set
        .mass()
        .map(|m| m.to_vec())
        .unwrap_or_else(|| set.support.iter().map(|h| h * h * h).collect());
    let volume = set.volumes().unwrap_or_else(|| vec![1.0; set.len()]);
    let twin = cpu::build(params, &ph, field, &mass, &volume);

    // Stage 2-3: the sorted influence cache, exactly.
    let e = counters[counter::ENTRIES] as usize;
    assert_eq!(e, twin.entries.len(), "{name}: influence entries");
    let keys: Vec<u32> = read(ctx, &tree.entry_keys, e);
    let values: Vec<u32> = read(ctx, &tree.entry_values, e);
    let gpu_entries: Vec<(u32, u32)> = keys.into_iter().zip(values).collect();
    assert_eq!(gpu_entries, twin.entries, "{name}: sorted influence cache");
    // The particles were spread in Morton order, and each chunk's box bounds its supports.
    let order = cpu::morton_order(&params, &ph);
    assert_eq!(
        read::<u32>(ctx, &tree.particle_order, set.len()),
        order,
        "{name}: Morton order"
    );
    let chunks = e.div_ceil(octree::CHUNK as usize);
    let gpu_chunks: Vec<[f32; 4]> = read(ctx, &tree.chunk_bounds, 2 * chunks);
    let twin_values: Vec<u32> = twin.entries.iter().map(|e| e.1).collect();
    for (c, b) in cpu::chunk_bounds(&twin_values, &ph).iter().enumerate() {
        let (lo, hi) = (gpu_chunks[2 * c], gpu_chunks[2 * c + 1]);
        assert_eq!(
            [[lo[0], lo[1], lo[2]], [hi[0], hi[1], hi[2]]],
            *b,
            "{name}: chunk {c} bounds"
        );
    }
    // Each entry carries a copy of its particle.
    assert!(
        tree.entry_copies,
        "{name}: a test set's tree has room for the entries' copies"
    );
    let (twin_pos_h, twin_value) = cpu::entry_particles(&twin_values, &ph, field, &volume);
    assert_eq!(
        read::<[f32; 4]>(ctx, &tree.entry_pos_h, e),
        twin_pos_h,
        "{name}: entry particles"
    );
    assert_eq!(
        read::<[f32; 2]>(ctx, &tree.entry_value, e),
        twin_value,
        "{name}: entry values"
    );

    // Stage 4-5: occupied and internal nodes.
    let u = counters[counter::OCCUPIED] as usize;
    assert_eq!(
        read::<u32>(ctx, &tree.occupied_keys, u),
        twin.occupied,
        "{name}: occupied keys"
    );
    let a = counters[counter::INTERNAL] as usize;
    assert_eq!(
        read::<u32>(ctx, &tree.internal_keys, a),
        twin.internal,
        "{name}: internal keys"
    );
    assert_eq!(
        read::<u32>(ctx, &tree.internal_node, a),
        twin.internal_node,
        "{name}: internal node index"
    );

    // Stage 6: nodes (keys per level, parent and child links, ranges) and neighbours.
    let nodes_n = counters[counter::NODES] as usize;
    assert_eq!(nodes_n, twin.nodes.len(), "{name}: node count");
    let nodes: Vec<OctreeNode> = read(ctx, &tree.nodes, nodes_n);
    for (i, (g, c)) in nodes.iter().zip(&twin.nodes).enumerate() {
        assert_eq!(g, c, "{name}: node {i}");
    }
    let nbr: Vec<u32> = read(ctx, &tree.neighbours, 27 * nodes_n);
    assert_eq!(nbr, twin.neighbours, "{name}: neighbour links");

    // Influence lists as sets per node.
    for (i, n) in nodes.iter().enumerate() {
        let range = n.own_start as usize..(n.own_start + n.own_count) as usize;
        let g: BTreeSet<u32> = gpu_entries[range.clone()].iter().map(|e| e.1).collect();
        let c: BTreeSet<u32> = twin.entries[range].iter().map(|e| e.1).collect();
        assert_eq!(g, c, "{name}: influence list of node {i}");
    }

    // Stage 7: LOD particles to 1e-5 relative.
    let lod_pos: Vec<[f32; 4]> = read(ctx, &tree.lod_pos_h, a);
    let lod_val: Vec<f32> = read(ctx, &tree.lod_value, a);
    let lod_mass: Vec<f32> = read(ctx, &tree.lod_mass, a);
    let lod_count: Vec<f32> = read(ctx, &tree.lod_count, a);
    let lod_range: Vec<[f32; 2]> = read(ctx, &tree.lod_range, a);
    let lod_fills: Vec<[f32; 2]> = read(ctx, &tree.lod_fill, a);
    let lod_fill: Vec<f32> = lod_fills.iter().map(|f| f[0]).collect();
    let edge = params.origin_edge[3];
    let range = ParticleSet::field_range(field);
    let scale = (range[1] - range[0])
        .abs()
        .max(range[0].abs())
        .max(range[1].abs());
    for r in 0..a {
        let c = twin.lod[r];
        let close = |x: f32, y: f32, s: f32| (x - y).abs() <= 1e-5 * s.max(y.abs());
        for k in 0..3 {
            assert!(
                close(lod_pos[r][k], c.pos_h[k], edge),
                "{name}: LOD {r} position {:?} vs {:?}",
                lod_pos[r],
                c.pos_h
            );
        }
        assert!(
            close(lod_pos[r][3], c.pos_h[3], 0.0),
            "{name}: LOD {r} support {} vs {}",
            lod_pos[r][3],
            c.pos_h[3]
        );
        assert!(
            close(lod_val[r], c.value, scale),
            "{name}: LOD {r} value {} vs {}",
            lod_val[r],
            c.value
        );
        assert!(
            close(lod_mass[r], c.mass, 0.0),
            "{name}: LOD {r} mass {} vs {}",
            lod_mass[r],
            c.mass
        );
        assert_eq!(lod_count[r], c.count, "{name}: LOD {r} multiplicity");
        // The range of the originals' values: min and max are exact, and the
        // merged (weighted mean) value lies within it.
        assert_eq!(lod_range[r], c.value_range, "{name}: LOD {r} value range");
        // The fill: sums of eighths, the same on both sides; a node holding a
        // LOD particle is filled somewhere, and never more than whole.
        assert_eq!(lod_fill[r], c.fill, "{name}: LOD {r} fill");
        assert_eq!(lod_fills[r][1], c.near_fill, "{name}: LOD {r} near fill");
        assert!(
            (0.0..=1.0).contains(&c.near_fill),
            "{name}: LOD {r} near fill {}",
            c.near_fill
        );
        assert!(
            (0.0..=1.0).contains(&lod_fill[r]) && (c.mass <= 0.0 || lod_fill[r] > 0.0),
            "{name}: LOD {r} fill {} (mass {})",
            lod_fill[r],
            c.mass
        );
        if c.mass > 0.0 {
            let slack = 1e-5 * scale;
            assert!(
                lod_range[r][0] <= lod_range[r][1]
                    && lod_val[r] >= lod_range[r][0] - slack
                    && lod_val[r] <= lod_range[r][1] + slack,
                "{name}: LOD {r} value {} outside its originals' range {:?}",
                lod_val[r],
                lod_range[r]
            );
        }
    }
    // LOD influence cache: the CPU spread of the GPU's LOD particles, as sets.
    let le = counters[counter::LOD_ENTRIES] as usize;
    let mut lod_twin = cpu::spread(&params, &lod_pos, None, |r| {
        cpu::key_level(twin.internal[r])
    });
    cpu::sort(&mut lod_twin);
    let lk: Vec<u32> = read(ctx, &tree.lod_entry_keys, le);
    let lv: Vec<u32> = read(ctx, &tree.lod_entry_values, le);
    let lod_gpu: BTreeSet<(u32, u32)> = lk.into_iter().zip(lv).collect();
    assert_eq!(
        lod_gpu,
        lod_twin.into_iter().collect::<BTreeSet<_>>(),
        "{name}: LOD influence cache"
    );

    // Structure: every particle is referenced by its home node, children are contiguous.
    let homes = gpu_entries
        .iter()
        .filter(|e| e.1 & octree::HOME_FLAG != 0)
        .count();
    assert_eq!(
        homes,
        set.len(),
        "{name}: every particle has exactly one home reference"
    );
    for n in &nodes {
        if n.first_child != NONE {
            for c in 0..8 {
                let child = nodes[(n.first_child + c) as usize];
                assert_eq!(child.key >> 3, n.key, "{name}: child key");
                assert_eq!(child.level, n.level + 1);
            }
        }
    }
    assert_eq!(
        built.stats.nodes_per_level.iter().sum::<u32>(),
        nodes_n as u32,
        "{name}: nodes per level"
    );
}

#[test]
fn zhou_lookup_tables_match_coordinates() {
    for c in 0..8u32 {
        for j in 0..27u32 {
            let bits = [((c >> 2) & 1) as i32, ((c >> 1) & 1) as i32, (c & 1) as i32];
            let d = cpu::neighbour_direction(j);
            let u: Vec<i32> = (0..3).map(|a| bits[a] + d[a]).collect();
            let parent_dir: Vec<i32> = u.iter().map(|v| v.div_euclid(2)).collect();
            let child: Vec<i32> = u.iter().map(|v| v.rem_euclid(2)).collect();
            assert_eq!(
                cpu::lut_parent(c, j),
                ((parent_dir[0] + 1) * 9 + (parent_dir[1] + 1) * 3 + parent_dir[2] + 1) as u32
            );
            assert_eq!(
                cpu::lut_child(c, j),
                (child[0] * 4 + child[1] * 2 + child[2]) as u32
            );
        }
    }
    assert_eq!(
        cpu::lut_parent(0, 13),
        13,
        "a node is its own neighbour 13 under its own parent"
    );
}

#[test]
fn gpu_octree_equals_cpu_twin_on_scenes() {
    let ctx = common::gpu();
    let pipelines = OctreePipelines::new(&ctx).unwrap();
    for name in scenes::SCENES {
        let scene = scenes::by_name(name, 5).unwrap();
        let field = scene.particles.field(&scene.field).unwrap().to_vec();
        check_against_twin(
            name,
            &ctx,
            &pipelines,
            &scene.particles,
            &field,
            octree::DEFAULT_MAX_DEPTH,
        );
    }
    common::assert_validation_clean(&ctx);
}

#[test]
fn gpu_octree_equals_cpu_twin_around_partition_boundaries() {
    let ctx = common::gpu();
    let pipelines = OctreePipelines::new(&ctx).unwrap();
    // Sizes straddle the sort's 1024-key tiles and the scan's blocks; supports
    // span three orders of magnitude in the last sets.
    for (n, h_min, h_max, depth, seed) in [
        (1usize, 0.1, 0.1, 8u32, 1u64),
        (255, 0.05, 0.05, 8, 2),
        (1023, 0.04, 0.06, 8, 3),
        (1024, 0.04, 0.06, 6, 4),
        (1025, 0.04, 0.06, 9, 5),
        (4097, 0.01, 0.05, 8, 6),
        (20_000, 0.001, 1.0, 8, 7),
        (9_000, 0.0005, 0.5, 9, 8),
    ] {
        let set = scenes::random_set(n, h_min, h_max, seed);
        let field = set.field("value").unwrap().to_vec();
        check_against_twin(
            &format!("random n={n}"),
            &ctx,
            &pipelines,
            &set,
            &field,
            depth,
        );
    }
    common::assert_validation_clean(&ctx);
}

#[test]
fn large_supports_live_at_coarser_levels_and_are_never_dropped() {
    let ctx = common::gpu();
    let pipelines = OctreePipelines::new(&ctx).unwrap();
    let mut set = scenes::random_set(3000, 0.004, 0.006, 9);
    // A few particles whose supports are far larger than a leaf.
    for (k, h) in [0.9f32, 0.3, 0.12].iter().enumerate() {
        set.positions.push([0.2 + 0.3 * k as f32, 0.5, 0.5]);
        set.support.push(*h);
        set.fields[0].1.push(10.0 + k as f32);
    }
    let field = set.field("value").unwrap().to_vec();
    let built = octree::build_for(&ctx, &pipelines, &set, &field, 8).unwrap();
    let params = built.tree.read_params(&ctx).unwrap();
    let leaf_edge = cpu::level_edge(&params, params.depth[0]);
    for h in [0.3f32, 0.12] {
        assert!(
            h > leaf_edge,
            "test particle must exceed the leaf edge {leaf_edge}"
        );
        let level = cpu::home_level(&params, h);
        assert!(level < params.depth[0], "h = {h} stays at the leaf level");
        assert!(
            cpu::level_edge(&params, level) >= 2.0 * h,
            "home node edge holds the support's diameter"
        );
    }
    // Each big particle is referenced by every node of its level its support overlaps.
    let counters = built.tree.read_counters(&ctx).unwrap();
    let values: Vec<u32> = read(
        &ctx,
        &built.tree.entry_values,
        counters[counter::ENTRIES] as usize,
    );
    for i in 3000..3003u32 {
        let refs = values
            .iter()
            .filter(|v| *v & !octree::HOME_FLAG == i)
            .count();
        assert!((1..=8).contains(&refs), "particle {i}: {refs} references");
    }
    // And the field through the tree still matches the reference.
    assert_tree_samples_agree("large supports", &ctx, &pipelines, &set, &field);
    check_against_twin("large supports", &ctx, &pipelines, &set, &field, 8);
    common::assert_validation_clean(&ctx);
}

#[test]
fn buffers_grow_when_a_build_overflows() {
    let ctx = common::gpu();
    let pipelines = OctreePipelines::new(&ctx).unwrap();
    let scene = scenes::tsensor(2);
    let field = scene.particles.field("concentration").unwrap().to_vec();
    let particles =
        topocast::data::particles::GpuParticles::upload(&ctx, &scene.particles, &field).unwrap();
    let mut caps = Capacities::initial(particles.count, 8);
    caps.entries = 100;
    caps.occupied = 10;
    caps.internal = 2;
    caps.lod_entries = 4;
    caps.expected_depth = 1;
    let mut tree = Octree::new(&ctx, caps).unwrap();
    let small = tree.bytes();
    let mut timer = topocast::gpu::GpuTimer::new(&ctx, 16).unwrap();
    let stats = pipelines
        .build(&ctx, &particles, &mut tree, &mut timer)
        .unwrap();
    assert!(stats.attempts > 1, "the tiny buffers must have overflowed");
    assert!(tree.bytes() > small);
    let reference = octree::build_for(&ctx, &pipelines, &scene.particles, &field, 8).unwrap();
    assert_eq!(stats.influence_entries, reference.stats.influence_entries);
    assert_eq!(stats.nodes, reference.stats.nodes);
    assert_eq!(stats.lod_entries, reference.stats.lod_entries);
    common::assert_validation_clean(&ctx);
}

fn assert_tree_samples_agree(
    name: &str,
    ctx: &Context,
    pipelines: &OctreePipelines,
    set: &ParticleSet,
    field: &[f32],
) {
    let f = ReferenceField::new(set, field, Kernel::WendlandC2, Interpolant::Shepard);
    let points = common::covered_points(set, &f, 500, 21, 20_000, true);
    let built = octree::build_for(ctx, pipelines, set, field, 8).unwrap();
    let sums = pipelines
        .sample(
            ctx,
            &built.particles,
            &built.tree,
            &points,
            Kernel::WendlandC2,
            Interpolant::Shepard,
        )
        .unwrap();
    let worst = common::worst_sample_error(&f, field, &points, &sums);
    assert!(worst <= 1e-4, "{name}: worst relative error {worst}");
}

#[test]
fn field_through_the_octree_agrees_with_reference() {
    let ctx = common::gpu();
    let pipelines = OctreePipelines::new(&ctx).unwrap();
    for name in scenes::SCENES {
        let scene = scenes::by_name(name, 13).unwrap();
        let field = scene.particles.field(&scene.field).unwrap().to_vec();
        assert_tree_samples_agree(name, &ctx, &pipelines, &scene.particles, &field);
    }
    let set = scenes::random_set(20_000, 0.0005, 0.5, 14);
    let field = set.field("value").unwrap().to_vec();
    assert_tree_samples_agree(
        "supports over three orders of magnitude",
        &ctx,
        &pipelines,
        &set,
        &field,
    );
    common::assert_validation_clean(&ctx);
}

#[test]
fn neighbour_links_point_at_the_adjacent_node_of_the_same_level() {
    let set = scenes::random_set(3000, 0.01, 0.03, 17);
    let ph = pos_h(&set);
    let field = set.field("value").unwrap().to_vec();
    let b = topocast::gpu::bounds::bounds_reduce(&ph);
    let params = cpu::octree_setup(&b, 8, set.len() as u32);
    let ones = vec![1.0; set.len()];
    let tree = cpu::build(params, &ph, &field, &ones, &ones);
    let by_key: std::collections::HashMap<u32, usize> = tree
        .nodes
        .iter()
        .enumerate()
        .map(|(i, n)| (n.key, i))
        .collect();
    for (i, n) in tree.nodes.iter().enumerate() {
        let c = cpu::key_coords(n.key);
        for j in 0..27u32 {
            let d = cpu::neighbour_direction(j);
            let target = [c[0] + d[0], c[1] + d[1], c[2] + d[2]];
            let q = tree.neighbours[27 * i + j as usize];
            let inside = target.iter().all(|v| *v >= 0 && *v < (1 << n.level));
            let expected = inside
                .then(|| cpu::prefixed_key(cpu::shuffled_key(target, n.level), n.level))
                .and_then(|k| by_key.get(&k).copied());
            match expected {
                Some(e) => assert_eq!(q as usize, e, "node {i} direction {d:?}"),
                None => assert_eq!(q, NONE, "node {i} direction {d:?} points at {q}"),
            }
        }
    }
}

/// Appendix A: the node cache's walk and descent through the shuffled-key
/// stack that a subgroup prefix sum builds (glsl/octree/key_stack.glsl, as
/// raycast/tc.comp uses it) reach the node the CPU twin reaches by
/// coordinates, for points at every level (LOD levels included), from the
/// root and from other nodes. A stack holding each level's own 3 bits instead
/// of the prefix sum's path fails here: its keys match no node below level 1.
#[test]
fn key_stack_walk_and_descent_match_the_cpu_twin_at_every_level() {
    let ctx = common::gpu();
    let pipelines = OctreePipelines::new(&ctx).unwrap();
    // Supports over two decades, so that nodes live on many levels.
    let set = scenes::random_set(6000, 0.004, 0.08, 21);
    let field = set.field("value").unwrap().to_vec();
    let built = octree::build_for(&ctx, &pipelines, &set, &field, 8).unwrap();
    let params = built.tree.read_params(&ctx).unwrap();
    let ph = pos_h(&set);
    // The GPU's LOD weight without masses: h^3 (as check_against_twin builds it).
    let mass: Vec<f32> = set.support.iter().map(|h| h * h * h).collect();
    let ones = vec![1.0; set.len()];
    let twin = cpu::build(params, &ph, &field, &mass, &ones);
    let depth = params.depth[0];
    assert!(depth >= 4, "a tree deep enough to test ({depth})");
    let gpu_nodes: Vec<OctreeNode> = read(&ctx, &built.tree.nodes, twin.nodes.len());
    assert_eq!(gpu_nodes, twin.nodes, "node arrays");

    let mut rng = 0x9E37_79B9u32;
    let mut next = move || {
        rng ^= rng << 13;
        rng ^= rng >> 17;
        rng ^= rng << 5;
        rng
    };
    let edge = params.origin_edge[3];
    let origin = [
        params.origin_edge[0],
        params.origin_edge[1],
        params.origin_edge[2],
    ];
    let mut queries = Vec::new();
    for target in 0..=depth {
        for q in 0..48 {
            let x = if q % 3 == 0 {
                // A particle's centre: where the tree is deep.
                let p = ph[next() as usize % ph.len()];
                [p[0], p[1], p[2]]
            } else {
                // Anywhere in the root cube, and a little outside it.
                [0, 1, 2].map(|a| origin[a] + edge * ((next() % 1200) as f32 / 1000.0 - 0.1))
            };
            let start = if q % 2 == 0 {
                0
            } else {
                next() % twin.nodes.len() as u32
            };
            queries.push((x, target, start));
        }
    }
    let results = octree::key_walk(&ctx, &built.tree, &queries).unwrap();
    let mut deep = 0;
    for ((x, target, start), r) in queries.iter().zip(&results) {
        let (walked, steps) = cpu::walk(&twin, *start, *x, *target);
        assert_eq!(
            r[0], walked,
            "walk from {start} to {x:?} at level {target}: GPU {} CPU {walked}",
            r[0]
        );
        assert_eq!(r[3], steps, "walk steps from {start} to {x:?}");
        let descended = cpu::descend(&twin, *x, *target);
        assert_eq!(r[1], descended, "descent to {x:?} at level {target}");
        let c = cpu::node_coords(&params, *x, *target);
        let key = cpu::prefixed_key(cpu::shuffled_key(c, *target), *target);
        assert_eq!(r[2], key, "stack key of {x:?} at level {target}");
        if twin.nodes[descended as usize].level >= 3 {
            deep += 1;
        }
    }
    assert!(
        deep > queries.len() / 4,
        "only {deep} queries reached level 3"
    );
    common::assert_validation_clean(&ctx);
}

#[test]
fn a_set_too_large_for_one_binding_is_refused_with_what_fits() {
    use topocast::octree::Capacities;
    let limit = 128u64 << 20;
    let fits = Capacities::largest_set_that_fits(limit, 16);
    assert!(fits > 1_000_000, "{fits}");
    let first = |n: u32| Capacities::initial(n, 16).within(limit).largest_buffer().1;
    assert!(first(fits) <= limit);
    assert!(first(fits + 1) > limit);
    // The node-sized guesses are held within one binding; the particles' own
    // buffers (16 bytes each) set the bound.
    assert_eq!(fits, (limit / 16) as u32);
    // One tree refuses such a set up front, naming its size, the budget and
    // the largest set that fits (the commands split it instead: tests/split.rs).
    let ctx = common::gpu();
    if ctx.info().max_storage_buffer_range as u64 > limit {
        return; // a device that binds more holds 9 x 10^6 in one tree
    }
    let pipelines = topocast::octree::OctreePipelines::new(&ctx).unwrap();
    let n = 9_000_000;
    let set = topocast::ParticleSet {
        positions: (0..n)
            .map(|i| [(i % 1000) as f32 * 1e-3, 0.5, 0.5])
            .collect(),
        support: vec![0.01; n],
        fields: Vec::new(),
    };
    let field = vec![0.0f32; n];
    let depth = topocast::octree::DEFAULT_MAX_DEPTH;
    assert!(!topocast::octree::fits_one_tree(&ctx, n, depth));
    assert!(topocast::octree::chunks_for(&ctx, n, depth) >= 2);
    let err = match topocast::octree::build_for(&ctx, &pipelines, &set, &field, depth) {
        Err(e) => e.to_string(),
        Ok(_) => panic!("9 x 10^6 particles built one tree on a 128 MiB binding"),
    };
    assert!(
        err.contains("9000000 particles do not fit")
            && err.contains("bytes per storage buffer")
            && err.contains("the largest set that fits has at most"),
        "{err}"
    );
}
