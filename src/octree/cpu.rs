//! CPU twin of the octree build, stage by stage, with the names and the f32
//! arithmetic of the shaders in `glsl/octree/`. The tests build both and
//! compare them; each stage here takes the previous stage's output so that a
//! test can also feed it the GPU's.

use super::{HOME_FLAG, NONE};
use crate::gpu::types::{Bounds, OctreeNode, OctreeParams};

/// Key of an unused ancestor slot: it sorts last and [`unique`] skips it.
pub const INVALID_KEY: u32 = u32::MAX;

/// 2^e as an exact f32 (GLSL `ldexp(1.0, e)`), for |e| < 127.
pub fn exp2i(e: i32) -> f32 {
    f32::from_bits(((127 + e) as u32) << 23)
}

/// `glsl/octree/setup.comp`.
pub fn octree_setup(b: &Bounds, max_depth: u32, particles: u32) -> OctreeParams {
    let extent = [0, 1, 2].map(|a| (b.hi[a] - b.lo[a]).max(0.0));
    let mut edge = extent[0].max(extent[1]).max(extent[2]);
    let empty = b.count[0] == 0 || !(edge > 0.0);
    if empty {
        edge = 1.0;
    }
    // frexp: edge = m 2^e with m in [0.5, 1); a power of two stays itself.
    let bits = edge.to_bits();
    let mut e = ((bits >> 23) & 0xff) as i32 - 126;
    if bits & 0x7f_ffff == 0 {
        e -= 1;
    }
    let edge = exp2i(e);
    let mut depth = 0u32;
    let h_min = b.hi[3];
    while !empty && depth < max_depth && edge * exp2i(-((depth + 1) as i32)) >= 2.0 * h_min {
        depth += 1;
    }
    OctreeParams {
        origin_edge: if empty {
            [0.0, 0.0, 0.0, edge]
        } else {
            [b.lo[0], b.lo[1], b.lo[2], edge]
        },
        inv_edge: [exp2i(-e), 0.0, 0.0, 0.0],
        depth: [depth, max_depth, particles, 0],
    }
}

/// Node edge at `level`, L 2^-level, exact (`level_edge` of glsl/octree/common.glsl).
pub fn level_edge(t: &OctreeParams, level: u32) -> f32 {
    t.origin_edge[3] * exp2i(-(level as i32))
}

fn level_inv_edge(t: &OctreeParams, level: u32) -> f32 {
    t.inv_edge[0] * exp2i(level as i32)
}

/// `home_level` of glsl/octree/common.glsl.
pub fn home_level(t: &OctreeParams, h: f32) -> u32 {
    let mut level = t.depth[0];
    while level > 0 && level_edge(t, level) < 2.0 * h {
        level -= 1;
    }
    level
}

/// `node_coords` of glsl/octree/common.glsl.
pub fn node_coords(t: &OctreeParams, x: [f32; 3], level: u32) -> [i32; 3] {
    let s = level_inv_edge(t, level);
    let max = (1i32 << level) - 1;
    [0, 1, 2].map(|a| (((x[a] - t.origin_edge[a]) * s).floor() as i32).clamp(0, max))
}

/// Eq. (2): x1y1z1 x2y2z2 ..., the root's child bits highest.
pub fn shuffled_key(c: [i32; 3], level: u32) -> u32 {
    let mut key = 0u32;
    for b in 0..level {
        key |= (((c[0] as u32) >> b) & 1) << (3 * b + 2);
        key |= (((c[1] as u32) >> b) & 1) << (3 * b + 1);
        key |= (((c[2] as u32) >> b) & 1) << (3 * b);
    }
    key
}

/// A shuffled key with a 1 bit set above its `3 * level` bits, so that keys of all
/// levels are distinct (the root's is 1); `prefixed_key` of glsl/octree/common.glsl.
pub fn prefixed_key(key: u32, level: u32) -> u32 {
    (1 << (3 * level)) | key
}

/// The level of a prefixed key, from its highest set bit (`key_level` of
/// glsl/octree/common.glsl).
pub fn key_level(prefixed: u32) -> u32 {
    (31 - prefixed.leading_zeros()) / 3
}

/// `glsl/octree/chunk_bounds.comp`: per chunk of `CHUNK` entries, the box
/// (lo, hi) holding the supports of the particles they reference.
pub fn chunk_bounds(entry_values: &[u32], pos_h: &[[f32; 4]]) -> Vec<[[f32; 3]; 2]> {
    entry_values
        .chunks(super::CHUNK as usize)
        .map(|chunk| {
            let mut b = [[3.0e38f32; 3], [-3.0e38f32; 3]];
            for v in chunk {
                let p = pos_h[(v & !HOME_FLAG) as usize];
                for a in 0..3 {
                    b[0][a] = b[0][a].min(p[a] - p[3]);
                    b[1][a] = b[1][a].max(p[a] + p[3]);
                }
            }
            b
        })
        .collect()
}

/// `glsl/octree/chunk_bounds.comp`: per entry, its particle's position and
/// support radius, and its value and volume.
pub fn entry_particles(
    entry_values: &[u32],
    pos_h: &[[f32; 4]],
    value: &[f32],
    volume: &[f32],
) -> (Vec<[f32; 4]>, Vec<[f32; 2]>) {
    entry_values
        .iter()
        .map(|v| {
            let j = (v & !HOME_FLAG) as usize;
            (pos_h[j], [value[j], volume[j]])
        })
        .unzip()
}

/// `glsl/octree/spread.comp` pass 2 and the sort after it: the particles'
/// indices in the (stable) order of their Morton keys at `ORDER_LEVEL`.
pub fn morton_order(t: &OctreeParams, pos_h: &[[f32; 4]]) -> Vec<u32> {
    let level = super::ORDER_LEVEL;
    let mut keyed: Vec<(u32, u32)> = pos_h
        .iter()
        .enumerate()
        .map(|(i, p)| {
            (
                shuffled_key(node_coords(t, [p[0], p[1], p[2]], level), level),
                i as u32,
            )
        })
        .collect();
    sort(&mut keyed);
    keyed.into_iter().map(|(_, i)| i).collect()
}

/// `glsl/octree/spread.comp`: (node key, particle | home flag) for every node
/// of `level_of(i)` that particle i's support overlaps, slot by slot (slot s
/// spreads particle `order[s]`, or s without an order).
pub fn spread(
    t: &OctreeParams,
    pos_h: &[[f32; 4]],
    order: Option<&[u32]>,
    level_of: impl Fn(usize) -> u32,
) -> Vec<(u32, u32)> {
    let mut out = Vec::new();
    for slot in 0..pos_h.len() {
        let i = order.map_or(slot, |o| o[slot] as usize);
        let p = &pos_h[i];
        if !(p[3] > 0.0) {
            continue;
        }
        let level = level_of(i);
        let lo = node_coords(t, [p[0] - p[3], p[1] - p[3], p[2] - p[3]], level);
        let hi = node_coords(t, [p[0] + p[3], p[1] + p[3], p[2] + p[3]], level);
        let home = node_coords(t, [p[0], p[1], p[2]], level);
        for z in lo[2]..=hi[2] {
            for y in lo[1]..=hi[1] {
                for x in lo[0]..=hi[0] {
                    let flag = if [x, y, z] == home { HOME_FLAG } else { 0 };
                    out.push((
                        prefixed_key(shuffled_key([x, y, z], level), level),
                        i as u32 | flag,
                    ));
                }
            }
        }
    }
    out
}

/// The stable sort the GPU's radix sort performs.
pub fn sort(pairs: &mut [(u32, u32)]) {
    pairs.sort_by_key(|(k, _)| *k);
}

/// `glsl/octree/unique.comp`: each distinct valid key and where its run starts.
pub fn unique(sorted_keys: &[u32]) -> (Vec<u32>, Vec<u32>) {
    let mut keys = Vec::new();
    let mut starts = Vec::new();
    for (j, k) in sorted_keys.iter().enumerate() {
        if *k != INVALID_KEY && (j == 0 || sorted_keys[j - 1] != *k) {
            keys.push(*k);
            starts.push(j as u32);
        }
    }
    (keys, starts)
}

/// `glsl/octree/ancestors.comp`: `slots` ancestor keys per occupied node.
pub fn ancestors(occupied: &[u32], slots: u32) -> Vec<(u32, u32)> {
    let mut out = Vec::with_capacity(occupied.len() * slots as usize);
    for (u, key) in occupied.iter().enumerate() {
        let level = key_level(*key);
        let bare = key ^ (1 << (3 * level));
        for t in 0..slots {
            let k = if t < level {
                prefixed_key(bare >> (3 * (level - t)), t)
            } else {
                INVALID_KEY
            };
            out.push((k, u as u32));
        }
    }
    out
}

/// `glsl/octree/levels.comp`: rank in A of the first internal node of each level 0..16.
pub fn levels(internal: &[u32]) -> Vec<u32> {
    (0..=16u32)
        .map(|l| {
            if l <= 10 {
                internal.partition_point(|k| *k < (1 << (3 * l))) as u32
            } else {
                internal.len() as u32
            }
        })
        .collect()
}

/// Zhou's lookup tables (see `lut_parent` in glsl/octree/common.glsl).
pub fn lut_parent(c: u32, j: u32) -> u32 {
    let u = child_bits(c).map2(neighbour_direction(j), |a, b| a + b);
    let p = u.map(|v| v.div_euclid(2));
    ((p[0] + 1) * 9 + (p[1] + 1) * 3 + (p[2] + 1)) as u32
}

/// Zhou's second table: which child (0..8) of the parent's neighbour
/// [`lut_parent`] the neighbour of child `c` in direction `j` is.
pub fn lut_child(c: u32, j: u32) -> u32 {
    let u = child_bits(c).map2(neighbour_direction(j), |a, b| (a + b).rem_euclid(2));
    (u[0] * 4 + u[1] * 2 + u[2]) as u32
}

/// Direction `j` in 0..27 as (dx, dy, dz) in -1..=1 each; 13 is (0, 0, 0).
pub fn neighbour_direction(j: u32) -> [i32; 3] {
    [
        (j / 9) as i32 - 1,
        ((j / 3) % 3) as i32 - 1,
        (j % 3) as i32 - 1,
    ]
}

fn child_bits(c: u32) -> [i32; 3] {
    [((c >> 2) & 1) as i32, ((c >> 1) & 1) as i32, (c & 1) as i32]
}

trait Map2 {
    fn map2(self, other: Self, f: impl Fn(i32, i32) -> i32) -> Self;
}

impl Map2 for [i32; 3] {
    fn map2(self, other: Self, f: impl Fn(i32, i32) -> i32) -> Self {
        [
            f(self[0], other[0]),
            f(self[1], other[1]),
            f(self[2], other[2]),
        ]
    }
}

/// `glsl/octree/nodes.comp` (both passes) and `glsl/octree/neighbours.comp`.
pub fn nodes(
    internal: &[u32],
    occupied: &[u32],
    occupied_start: &[u32],
    entries: u32,
) -> (Vec<u32>, Vec<OctreeNode>, Vec<u32>) {
    let a = internal.len();
    let rank = |key: u32| internal.binary_search(&key).ok();
    let internal_node: Vec<u32> = internal
        .iter()
        .map(|k| {
            if *k == 1 {
                0
            } else {
                1 + 8 * rank(k >> 3).expect("parent of an internal node is internal") as u32
                    + (k & 7)
            }
        })
        .collect();
    let count = 1 + 8 * a;
    let mut nodes = Vec::with_capacity(count);
    for i in 0..count {
        let (key, parent, level) = if i == 0 {
            (1u32, NONE, 0u32)
        } else {
            let r = (i - 1) / 8;
            (
                (internal[r] << 3) | ((i as u32 - 1) & 7),
                internal_node[r],
                key_level(internal[r]) + 1,
            )
        };
        let first_child = rank(key).map(|r| 1 + 8 * r as u32).unwrap_or(NONE);
        let (own_start, own_count) = match occupied.binary_search(&key) {
            Ok(u) => {
                let end = if u + 1 < occupied.len() {
                    occupied_start[u + 1]
                } else {
                    entries
                };
                (occupied_start[u], end - occupied_start[u])
            }
            Err(_) => (0, 0),
        };
        nodes.push(OctreeNode {
            key,
            parent,
            first_child,
            level,
            own_start,
            own_count,
            lod_start: 0,
            lod_count: 0,
        });
    }
    let mut neighbours = vec![NONE; 27 * count];
    if count > 0 {
        neighbours[13] = 0;
    }
    // Top-down: parents come before children in the array.
    for t in 1..count {
        let p = nodes[t].parent as usize;
        let c = (t as u32 - 1) & 7;
        for j in 0..27u32 {
            let q = neighbours[27 * p + lut_parent(c, j) as usize];
            let fc = if q == NONE {
                NONE
            } else {
                nodes[q as usize].first_child
            };
            neighbours[27 * t + j as usize] = if fc == NONE {
                NONE
            } else {
                fc + lut_child(c, j)
            };
        }
    }
    (internal_node, nodes, neighbours)
}

/// One level-of-detail particle.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct LodParticle {
    /// Mass-weighted centre and the reach of its particles' supports from it,
    /// at most its node's edge.
    pub pos_h: [f32; 4],
    /// Mass-weighted mean of the values it stands for.
    pub value: f32,
    /// Total mass it stands for.
    pub mass: f32,
    /// Total volume it stands for.
    pub volume: f32,
    /// Original particles it stands for.
    pub count: f32,
    /// (min, max) of the original values in reach of its node: every
    /// particle its leaves' influence lists hold.
    pub value_range: [f32; 2],
    /// The share of its node's volume in nodes home to particles (such a
    /// node counts whole), recursively.
    pub fill: f32,
    /// The least fill of its node and the node's 26 neighbours at its level
    /// ([`lod_near`]).
    pub near_fill: f32,
}

fn distance(a: [f32; 3], b: [f32; 3]) -> f32 {
    let d = [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
    (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt()
}

/// `glsl/octree/lod_near.comp`: each LOD particle's near fill, the least
/// fill of its node and the node's 26 neighbours at its level (a neighbour
/// the level lacks counts 0, one home to a particle 1).
pub fn lod_near(
    lod: &mut [LodParticle],
    internal_node: &[u32],
    nodes: &[OctreeNode],
    neighbours: &[u32],
    entry_values: &[u32],
) {
    for r in 0..lod.len() {
        let t = internal_node[r] as usize;
        let mut near = 1.0f32;
        for j in 0..27 {
            let m = neighbours[27 * t + j];
            let f = if m == NONE {
                0.0
            } else {
                let n = nodes[m as usize];
                let own = &entry_values[n.own_start as usize..(n.own_start + n.own_count) as usize];
                if own.iter().any(|v| v & HOME_FLAG != 0) {
                    1.0
                } else if n.first_child != NONE {
                    lod[(n.first_child as usize - 1) / 8].fill
                } else {
                    0.0
                }
            };
            near = near.min(f);
        }
        lod[r].near_fill = near;
    }
}

/// `glsl/octree/lod_merge.comp`, all levels bottom-up. `particles` gives
/// (pos_h, value, mass, volume) of an original particle.
pub fn lod_merge(
    t: &OctreeParams,
    internal: &[u32],
    internal_node: &[u32],
    nodes: &[OctreeNode],
    entry_values: &[u32],
    particles: impl Fn(usize) -> ([f32; 4], f32, f32, f32),
) -> Vec<LodParticle> {
    let mut lod = vec![LodParticle::default(); internal.len()];
    for r in (0..internal.len()).rev() {
        // Deeper levels have larger ranks, so reverse rank order is bottom-up.
        let level = key_level(internal[r]);
        let first_child = nodes[internal_node[r] as usize].first_child as usize;
        let mut items: Vec<([f32; 4], f32, f32, f32, f32)> = Vec::new();
        let mut range = [f32::INFINITY, f32::NEG_INFINITY];
        let mut fill = 0.0f32;
        for c in 0..8 {
            let child = nodes[first_child + c];
            let mut has_home = false;
            if child.first_child != NONE {
                let l = lod[(child.first_child as usize - 1) / 8];
                items.push((l.pos_h, l.value, l.mass, l.volume, l.count));
                if l.value_range[0] <= l.value_range[1] {
                    range = [
                        range[0].min(l.value_range[0]),
                        range[1].max(l.value_range[1]),
                    ];
                }
            }
            for e in child.own_start..child.own_start + child.own_count {
                let v = entry_values[e as usize];
                let (p, q, m, vol) = particles((v & !HOME_FLAG) as usize);
                // Every value in reach of the node counts towards its range;
                // only its home particles merge.
                range = [range[0].min(q), range[1].max(q)];
                if v & HOME_FLAG != 0 {
                    items.push((p, q, m, vol, 1.0));
                    has_home = true;
                }
            }
            fill += if has_home {
                1.0
            } else if child.first_child != NONE {
                lod[(child.first_child as usize - 1) / 8].fill
            } else {
                0.0
            };
        }
        let (mut w_sum, mut wq_sum, mut v_sum, mut n_sum) = (0.0f32, 0.0f32, 0.0f32, 0.0f32);
        let mut wp_sum = [0.0f32; 3];
        for (p, q, w, v, n) in &items {
            n_sum += n;
            w_sum += w;
            for a in 0..3 {
                wp_sum[a] += w * p[a];
            }
            wq_sum += w * q;
            v_sum += v;
        }
        let fill = fill * 0.125;
        if !(w_sum > 0.0) {
            lod[r].fill = fill;
            lod[r].near_fill = fill;
            lod[r].value_range = range;
            continue;
        }
        let centre = wp_sum.map(|s| s / w_sum);
        let mut reach = 0.0f32;
        for (p, _, _, _, _) in &items {
            if p[3] > 0.0 {
                reach = reach.max(distance([p[0], p[1], p[2]], centre) + p[3]);
            }
        }
        lod[r] = LodParticle {
            pos_h: [
                centre[0],
                centre[1],
                centre[2],
                reach.min(level_edge(t, level)),
            ],
            value: wq_sum / w_sum,
            mass: w_sum,
            volume: v_sum,
            count: n_sum,
            value_range: range,
            fill,
            near_fill: fill,
        };
    }
    lod
}

/// The whole CPU build.
pub struct CpuOctree {
    /// The octree frame the build used.
    pub params: OctreeParams,
    /// Sorted influence cache of the original particles: (node key, particle | home flag).
    pub entries: Vec<(u32, u32)>,
    /// Distinct keys of `entries`: the occupied nodes, sorted.
    pub occupied: Vec<u32>,
    /// Per occupied node, the index of its first entry.
    pub occupied_start: Vec<u32>,
    /// The internal nodes A: every ancestor of an occupied node, sorted keys.
    pub internal: Vec<u32>,
    /// Per internal node (rank in A), its index in `nodes`.
    pub internal_node: Vec<u32>,
    /// The node array, 1 + 8 |A| nodes, root first, siblings contiguous.
    pub nodes: Vec<OctreeNode>,
    /// 27 neighbour links per node (`super::NONE` where absent).
    pub neighbours: Vec<u32>,
    /// One LOD particle per internal node, by rank in A.
    pub lod: Vec<LodParticle>,
    /// Sorted influence cache of the LOD particles: (node key, LOD rank | home flag).
    pub lod_entries: Vec<(u32, u32)>,
}

/// Builds the tree from the octree frame `params` (the GPU's, or
/// [`octree_setup`]'s) and the particles' (pos_h, value, mass, volume).
pub fn build(
    params: OctreeParams,
    pos_h: &[[f32; 4]],
    value: &[f32],
    mass: &[f32],
    volume: &[f32],
) -> CpuOctree {
    let t = params;
    let order = morton_order(&t, pos_h);
    let mut entries = spread(&t, pos_h, Some(&order), |i| home_level(&t, pos_h[i][3]));
    sort(&mut entries);
    let keys: Vec<u32> = entries.iter().map(|e| e.0).collect();
    let (occupied, occupied_start) = unique(&keys);
    let mut anc = ancestors(&occupied, t.depth[1]);
    sort(&mut anc);
    let anc_keys: Vec<u32> = anc.iter().map(|e| e.0).collect();
    let (internal, _) = unique(&anc_keys);
    let (internal_node, mut nodes, neighbours) =
        nodes(&internal, &occupied, &occupied_start, entries.len() as u32);
    let values: Vec<u32> = entries.iter().map(|e| e.1).collect();
    let mut lod = lod_merge(&t, &internal, &internal_node, &nodes, &values, |i| {
        (pos_h[i], value[i], mass[i], volume[i])
    });
    lod_near(&mut lod, &internal_node, &nodes, &neighbours, &values);
    let lod_pos: Vec<[f32; 4]> = lod.iter().map(|l| l.pos_h).collect();
    let mut lod_entries = spread(&t, &lod_pos, None, |r| key_level(internal[r]));
    sort(&mut lod_entries);
    let lod_keys: Vec<u32> = lod_entries.iter().map(|e| e.0).collect();
    let (lod_occ, lod_start) = unique(&lod_keys);
    lod_ranges(&mut nodes, &lod_occ, &lod_start, lod_entries.len() as u32);
    CpuOctree {
        params: t,
        entries,
        occupied,
        occupied_start,
        internal,
        internal_node,
        nodes,
        neighbours,
        lod,
        lod_entries,
    }
}

/// `glsl/octree/lod_ranges.comp`.
pub fn lod_ranges(
    nodes: &mut [OctreeNode],
    lod_occupied: &[u32],
    lod_start: &[u32],
    lod_entries: u32,
) {
    for n in nodes.iter_mut() {
        if let Ok(u) = lod_occupied.binary_search(&n.key) {
            let end = if u + 1 < lod_occupied.len() {
                lod_start[u + 1]
            } else {
                lod_entries
            };
            n.lod_start = lod_start[u];
            n.lod_count = end - lod_start[u];
        }
    }
}

/// Eq. (1) at `x` through the CPU tree, as `glsl/field/sample_tree.comp`
/// gathers it (full detail): (numerator, denominator) in f64.
pub fn sample(
    tree: &CpuOctree,
    x: [f32; 3],
    pos_h: &[[f32; 4]],
    value: &[f32],
    kernel: crate::Kernel,
) -> (f64, f64) {
    let mut node = 0usize;
    for level in 0..16 {
        let fc = tree.nodes[node].first_child;
        if fc == NONE {
            break;
        }
        let c = node_coords(&tree.params, x, level + 1).map(|v| v & 1);
        node = (fc + (c[0] * 4 + c[1] * 2 + c[2]) as u32) as usize;
    }
    let (mut num, mut den) = (0.0, 0.0);
    let mut cur = node as u32;
    while cur != NONE {
        let n = tree.nodes[cur as usize];
        for e in n.own_start..n.own_start + n.own_count {
            let j = (tree.entries[e as usize].1 & !HOME_FLAG) as usize;
            let p = pos_h[j];
            let d2 = (0..3)
                .map(|a| (x[a] as f64 - p[a] as f64).powi(2))
                .sum::<f64>();
            let h = p[3] as f64;
            if d2 < h * h {
                let w = kernel.weight(d2.sqrt(), h);
                num += value[j] as f64 * w;
                den += w;
            }
        }
        cur = n.parent;
    }
    (num, den)
}

/// A node's coordinates at its level, from its level-prefixed key.
pub fn key_coords(prefixed: u32) -> [i32; 3] {
    let level = key_level(prefixed);
    let key = prefixed ^ (1 << (3 * level));
    let mut c = [0i32; 3];
    for b in 0..level {
        c[0] |= (((key >> (3 * b + 2)) & 1) as i32) << b;
        c[1] |= (((key >> (3 * b + 1)) & 1) as i32) << b;
        c[2] |= (((key >> (3 * b)) & 1) as i32) << b;
    }
    c
}

/// Whether node `n` holds `x` (its coordinates at its level are x's).
fn holds(tree: &CpuOctree, n: &OctreeNode, x: [f32; 3]) -> bool {
    node_coords(&tree.params, x, n.level) == key_coords(n.key)
}

/// `descend_key_stack` of glsl/octree/key_stack.glsl, by coordinates: from
/// the root, the deepest node at level <= `target` that holds `x`.
pub fn descend(tree: &CpuOctree, x: [f32; 3], target: u32) -> u32 {
    let mut node = 0u32;
    for level in 0..target.min(15) {
        let fc = tree.nodes[node as usize].first_child;
        if fc == NONE {
            break;
        }
        let c = node_coords(&tree.params, x, level + 1).map(|v| v & 1);
        node = fc + (c[0] * 4 + c[1] * 2 + c[2]) as u32;
    }
    node
}

/// `walk_key_stack` of glsl/octree/key_stack.glsl (section 4.1), by
/// coordinates: from `start` (NONE: the root), the deepest node at level <=
/// `target` that holds `x`, with the steps taken; after 48 steps it starts
/// again from the root; NONE after 64 steps or above the root.
pub fn walk(tree: &CpuOctree, start: u32, x: [f32; 3], target: u32) -> (u32, u32) {
    let mut node = if start == NONE { 0 } else { start };
    let mut steps = 0;
    for it in 0..64 {
        steps += 1;
        if it == 48 {
            node = 0; // a walk that has not arrived starts again from the root
        }
        let n = tree.nodes[node as usize];
        if holds(tree, &n, x) {
            if n.level >= target || n.first_child == NONE {
                return (node, steps);
            }
            let c = node_coords(&tree.params, x, n.level + 1).map(|v| v & 1);
            node = n.first_child + (c[0] * 4 + c[1] * 2 + c[2]) as u32;
            continue;
        }
        let own = key_coords(n.key);
        let c = node_coords(&tree.params, x, n.level);
        let d = [0, 1, 2].map(|a| (c[a] - own[a]).clamp(-1, 1));
        let j = ((d[0] + 1) * 9 + (d[1] + 1) * 3 + (d[2] + 1)) as usize;
        let q = tree.neighbours[27 * node as usize + j];
        if q != NONE {
            node = q;
            continue;
        }
        if n.parent == NONE {
            return (NONE, steps);
        }
        node = n.parent;
    }
    (NONE, steps)
}
