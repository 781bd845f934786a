//! GPU primitives against their CPU twins: scan, radix sort, bounds, grid.
//! Sizes straddle the tile/block boundaries (1024) and the scan's levels.

mod common;

use rand::{Rng, SeedableRng};
use topocast::data::particles::GpuParticles;
use topocast::gpu::bounds::{bounds_reduce, BoundsReduce};
use topocast::gpu::scan::{exclusive_scan_cpu, CountSource, Scan, ScanScratch};
use topocast::gpu::sort::{radix_sort_cpu, RadixSort, SortScratch, SortShape};
use topocast::gpu::types::{Bounds, GridParams};
use topocast::render::grid::{
    grid_cell_keys, grid_cell_ranges, grid_setup, GridPipelines, UniformGrid,
};

fn read_u32(ctx: &topocast::Context, b: &topocast::gpu::Buffer, n: usize) -> Vec<u32> {
    ctx.read_pod::<u32>(b, n).unwrap()
}

#[test]
fn scan_matches_cpu_at_block_and_level_boundaries() {
    let ctx = common::gpu();
    let scan = Scan::new(&ctx).unwrap();
    let mut rng = rand_pcg::Pcg64::seed_from_u64(1);
    for n in [1usize, 2, 1023, 1024, 1025, 4096 + 7, 1024 * 1024 + 3] {
        let data: Vec<u32> = (0..n).map(|_| rng.gen_range(0..100)).collect();
        let buf = ctx
            .upload_buffer("scan data", bytemuck::cast_slice(&data))
            .unwrap();
        let scratch = ScanScratch::new(&ctx, "test", n as u32).unwrap();
        let count = ctx
            .upload_buffer("scan count", bytemuck::cast_slice(&[7u32, n as u32]))
            .unwrap();
        ctx.submit_and_wait("scan test", |cmd| {
            scan.record(
                &ctx,
                cmd,
                &buf,
                CountSource {
                    buffer: &count,
                    index: 1,
                },
                &scratch,
            );
            Ok(())
        })
        .unwrap();
        let mut expected = data.clone();
        let total = exclusive_scan_cpu(&mut expected);
        assert_eq!(read_u32(&ctx, &buf, n), expected, "scan of {n}");
        assert_eq!(
            read_u32(&ctx, &scratch.control, 1),
            vec![total],
            "grand total of {n}"
        );
    }
    common::assert_validation_clean(&ctx);
}

#[test]
fn radix_sort_is_stable_and_matches_cpu() {
    let ctx = common::gpu();
    // The device's shape (8-bit digits here) and the 4-bit fallback of a
    // device with little shared memory.
    let shapes = [
        SortShape::for_device(ctx.info()),
        SortShape::with_digit_bits(ctx.info(), 4),
    ];
    assert_eq!(shapes[0].digit_bits, 8, "{:?}", shapes[0]);
    assert_eq!(shapes[1].digit_bits, 4);
    let sorts = shapes.map(|shape| (shape, RadixSort::with_shape(&ctx, shape).unwrap()));
    let mut rng = rand_pcg::Pcg64::seed_from_u64(2);
    for (shape, sort, n, bits) in sorts.iter().flat_map(|(shape, sort)| {
        [
            (2usize, 4u32),
            (1023, 7),
            (1024, 17),
            (1025, 12),
            (5000, 3),
            (16_385, 9),
            (70_001, 17),
            (20_000, 32),
            (200_000, 24),
        ]
        .map(|(n, bits)| (shape, sort, n, bits))
    }) {
        let mask = if bits == 32 {
            u32::MAX
        } else {
            (1 << bits) - 1
        };
        // Few distinct keys for small `bits`, so stability is exercised.
        let keys: Vec<u32> = (0..n).map(|_| rng.gen::<u32>() & mask).collect();
        let values: Vec<u32> = (0..n as u32).collect();
        let kb = ctx
            .upload_buffer("keys", bytemuck::cast_slice(&keys))
            .unwrap();
        let vb = ctx
            .upload_buffer("values", bytemuck::cast_slice(&values))
            .unwrap();
        let scratch = SortScratch::new(&ctx, "test", n as u32).unwrap();
        let count = ctx
            .upload_buffer("sort count", bytemuck::cast_slice(&[n as u32]))
            .unwrap();
        ctx.submit_and_wait("sort test", |cmd| {
            sort.record(
                &ctx,
                cmd,
                &kb,
                &vb,
                CountSource {
                    buffer: &count,
                    index: 0,
                },
                bits,
                &scratch,
            );
            Ok(())
        })
        .unwrap();
        let (mut ek, mut ev) = (keys.clone(), values.clone());
        radix_sort_cpu(&mut ek, &mut ev, bits);
        assert_eq!(
            read_u32(&ctx, &kb, n),
            ek,
            "keys, n = {n}, bits = {bits}, {shape:?}"
        );
        assert_eq!(
            read_u32(&ctx, &vb, n),
            ev,
            "values (stability), n = {n}, bits = {bits}, {shape:?}"
        );
    }
    common::assert_validation_clean(&ctx);
}

#[test]
fn grid_build_matches_its_cpu_twin_stage_by_stage() {
    let ctx = common::gpu();
    let pipelines = GridPipelines::new(&ctx).unwrap();
    for (n, h_min, h_max, seed) in [
        (1usize, 0.05, 0.05, 3u64),
        (1500, 0.01, 0.08, 4),
        (40_000, 0.002, 0.02, 5),
        (3000, 1e-4, 0.5, 6),
    ] {
        let set = topocast::sim::scenes::random_set(n, h_min, h_max, seed);
        let field = set.field("value").unwrap().to_vec();
        let gpu = GpuParticles::upload(&ctx, &set, &field).unwrap();
        let grid = UniformGrid::new(&ctx, n as u32).unwrap();
        ctx.submit_and_wait("grid test", |cmd| {
            pipelines.record(&ctx, cmd, &gpu, &grid);
            Ok(())
        })
        .unwrap();
        let pos_h: Vec<[f32; 4]> = set
            .positions
            .iter()
            .zip(&set.support)
            .map(|(p, h)| [p[0], p[1], p[2], *h])
            .collect();
        let bounds: Bounds = ctx.read_pod::<Bounds>(&grid.bounds, 1).unwrap()[0];
        assert_eq!(bounds, bounds_reduce(&pos_h), "bounds, n = {n}");
        let params: GridParams = ctx.read_pod::<GridParams>(&grid.params, 1).unwrap()[0];
        assert_eq!(
            params,
            grid_setup(&bounds, grid.table_size),
            "grid setup, n = {n}"
        );
        let (mut keys, mut order) = grid_cell_keys(&pos_h, &params);
        radix_sort_cpu(&mut keys, &mut order, grid.table_size.trailing_zeros());
        let (start, end) = grid_cell_ranges(&keys, grid.table_size);
        assert_eq!(
            read_u32(&ctx, &grid.cell_start, start.len()),
            start,
            "cell starts, n = {n}"
        );
        assert_eq!(
            read_u32(&ctx, &grid.cell_end, end.len()),
            end,
            "cell ends, n = {n}"
        );
        let sorted: Vec<[f32; 4]> = bytemuck::cast_slice(
            &ctx.read_buffer(&grid.sorted_pos_h, 0, n as u64 * 16)
                .unwrap(),
        )
        .to_vec();
        let expected: Vec<[f32; 4]> = order.iter().map(|i| pos_h[*i as usize]).collect();
        assert_eq!(sorted, expected, "sorted particles, n = {n}");
    }
    common::assert_validation_clean(&ctx);
}

#[test]
fn bounds_of_an_empty_set_are_empty() {
    let ctx = common::gpu();
    let reduce = BoundsReduce::new(&ctx).unwrap();
    let pos = ctx.storage_buffer("empty particles", 16).unwrap();
    let partials = ctx.storage_buffer("partials", 48).unwrap();
    let result = ctx.storage_buffer("bounds", 48).unwrap();
    ctx.submit_and_wait("empty bounds", |cmd| {
        reduce.record(&ctx, cmd, &pos, 0, &partials, &result);
        Ok(())
    })
    .unwrap();
    let b: Bounds = ctx.read_pod::<Bounds>(&result, 1).unwrap()[0];
    assert_eq!(b.count[0], 0);
    assert!(b.lo[0] > b.hi[0]);
    common::assert_validation_clean(&ctx);
}

#[test]
fn storage_buffers_beyond_the_device_range_are_refused_clearly() {
    let ctx = common::gpu();
    let limit = ctx.info().max_storage_buffer_range as u64;
    let err = ctx
        .storage_buffer("too large", limit + 4)
        .err()
        .expect("a buffer over maxStorageBufferRange is refused");
    let msg = err.to_string();
    assert!(
        msg.contains("too large") && msg.contains(&limit.to_string()),
        "{msg}"
    );
    assert!(ctx.storage_buffer("just fits", limit.min(1 << 20)).is_ok());
    common::assert_validation_clean(&ctx);
}
