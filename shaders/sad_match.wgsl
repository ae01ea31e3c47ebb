// vigil.sad_match — the `sad_match` kernel, a template appended to shaders/sad.wgsl at its
// `match` hole. src/gpu/kernels/sad.rs (`match_kernel`) fills the named holes (lines ending
// in `// @name`, see src/gpu/kernels/template.rs) for one variant: S columns per run, block
// radius R, ND disparities, texture sums on/off, right view on/off, and the code shape
// (`MatchVariant`: where the box sums live, SWAR pairs, unrolled disparities). The column
// loops are unrolled there (`c` = window column 0 .. S + 2R − 1, `i` = output column
// 0 .. S − 1) so every window value lives in a register; so is the disparity loop (`k`)
// of the fill and streaming phases (a loop, or unrolled); this file holds the row loops.
// CPU twin: src/cpu/sad.rs (`match_rows`).
//
// One invocation owns the S columns of one run and one strip of rows. It walks the rows
// entering the vertical window (`e`; the first 2R only fill the window), and for every
// disparity keeps the S + 2R window columns of |L − R| of the entering and leaving rows in
// registers (the right-image window slides one pixel per disparity), turns them into
// horizontal block sums with a running sum, slides the vertical box sums `bx` (NW words per
// output column: one per disparity, or with SWAR one per pair of disparities, two 16-bit
// sums in a word) and updates the per-pixel streaming minimum (best, second best outside
// best ± 1, parabola neighbours) and the right view's sliding window of minima, all in
// registers. No cost volume is stored anywhere.

// @variant
const S: u32 = 2u; // @s
const ND: u32 = 1u; // @nd
const NW: u32 = 1u; // @nw
const R: i32 = 0; // @r
const B: i32 = 1; // @b

fn absd(a: u32, b: u32) -> u32 { return select(b - a, a - b, a > b); } // @absd

// Vertical box sums of the 8 invocations: bx[lane * S * NW + i * NW + word] (workgroup
// memory), or of this invocation in a private array (the `bx_private` hole).
var<workgroup> bx: array<u32, 8u * S * NW>; // @bx_shared

@compute @workgroup_size(8, 1, 1)
fn sad_match(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(local_invocation_index) lane: u32) {
    let xs = i32(gid.x * S);
    let w = i32(P.width);
    let y0 = i32(gid.y * P.strip_h);
    if xs >= w || y0 >= i32(P.height) { return; }
    let y1 = min(y0 + i32(P.strip_h), i32(P.height));
    let nd = P.num_disp;
    // @bx_private
    let bo = lane * S * NW; // @bx_base
    for (var q = 0u; q < S * NW; q++) { bx[bo + q] = 0u; } // @bx_clear
    // Texture box sums of the run's columns: tb{i}.
    // @tb_vars
    // Fill: rows y0 − R .. y0 + R − 1 enter the vertical window; nothing is output yet.
    for (var e = y0 - R; e < y0 + R; e++) {
        // Window columns of row e: ln{c} (left), rn{c} (right at min_disp), tn{c} (texture).
        // @fill_loads
        // Horizontal texture sum th, added to tb{i}.
        // @fill_texture
        // Per disparity d: an{c} = |L − R|, running horizontal sum hn, box sums bx += hn;
        // the right window slides one pixel for d + 1.
        // @fill_kloop
    }
    // Streaming: row e enters, row eo = e − B leaves (once it was entered); output row y.
    for (var e = y0 + R; e < y1 + R; e++) {
        let eo = e - B;
        let has_old = eo >= y0 - R;
        let y = e - R;
        // Window columns of rows e (ln, rn, tn) and eo (lo, ro, to).
        // @loads
        // Texture box sums slide: tb{i} += th − tho.
        // @texture
        // Per output column: streaming minimum c1/k1 (best), c2 (second best outside
        // k1 ± 1), cm/cp (parabola neighbours), lag/p1/p2 (the last costs); rb{i}: right view.
        // @min_vars
        // Per disparity d: box sum v{i} = bx + hn − ho, masked cost c{i}, streaming minimum
        // update; the right view's oldest column leaves its window; the right windows slide.
        // @kloop
        let dend = P.min_disp + i32(nd);
        // The left view of each column; the right view's remaining minima.
        // @finish
    }
}
