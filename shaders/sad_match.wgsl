// vigil.sad_match — the `sad_match` kernel, a template appended to shaders/sad.wgsl at its
// `match` hole. src/gpu/kernels/sad.rs (`match_kernel`) fills the named holes (lines ending
// in `// @name`, see src/gpu/kernels/template.rs) for one variant: S columns per run, block
// radius R, ND disparities, texture sums on/off, right view on/off. The column loops are
// unrolled there (`c` = window column 0 .. S + 2R − 1, `i` = output column 0 .. S − 1) so
// every window value lives in a register; this file holds the loop structure.
// CPU twin: src/cpu/sad.rs (`match_rows`).
//
// One invocation owns the S columns of one run and one strip of rows. It walks the rows
// entering the vertical window (`e`; the first 2R only fill the window), and for every
// disparity (loop `k`) keeps the S + 2R window columns of |L − R| of the entering and
// leaving rows in registers (the right-image window slides one pixel per disparity), turns
// them into horizontal block sums with a running sum, slides the vertical box sums `bx`
// (workgroup memory, S × ND words per invocation) and updates the per-pixel streaming
// minimum (best, second best outside best ± 1, parabola neighbours) and the right view's
// sliding window of minima, all in registers. No cost volume is stored anywhere.

// @variant
const S: u32 = 2u; // @s
const ND: u32 = 1u; // @nd
const R: i32 = 0; // @r
const B: i32 = 1; // @b

fn absd(a: u32, b: u32) -> u32 { return select(b - a, a - b, a > b); }

// Vertical box sums of the 8 invocations: bx[lane * S * ND + i * ND + k].
var<workgroup> bx: array<u32, 8u * S * ND>;

@compute @workgroup_size(8, 1, 1)
fn sad_match(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(local_invocation_index) lane: u32) {
    let xs = i32(gid.x * S);
    let w = i32(P.width);
    let y0 = i32(gid.y * P.strip_h);
    if xs >= w || y0 >= i32(P.height) { return; }
    let y1 = min(y0 + i32(P.strip_h), i32(P.height));
    let nd = P.num_disp;
    let bo = lane * S * ND;
    for (var q = 0u; q < S * ND; q++) { bx[bo + q] = 0u; }
    // Texture box sums of the run's columns: tb{i}.
    // @tb_vars
    // Fill: rows y0 − R .. y0 + R − 1 enter the vertical window; nothing is output yet.
    for (var e = y0 - R; e < y0 + R; e++) {
        // Window columns of row e: ln{c} (left), rn{c} (right at min_disp), tn{c} (texture).
        // @fill_loads
        // Horizontal texture sum th, added to tb{i}.
        // @fill_texture
        for (var k = 0u; k < nd; k++) {
            let d = P.min_disp + i32(k);
            // an{c} = |L − R|, running horizontal sum hn, box sums bx += hn.
            // @fill_costs
            // The right window slides one pixel for disparity d + 1.
            // @fill_slide
            rn0 = pre_at(1u, xs - R - d - 1, e);
        }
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
        for (var k = 0u; k < nd; k++) {
            let d = P.min_disp + i32(k);
            // Box sum v{i} = bx + hn − ho, masked cost c{i}, streaming minimum update.
            // @costs
            // Right view: the oldest column's minimum leaves the window, the others shift.
            // @right_emit
            // The right windows slide one pixel for disparity d + 1.
            // @slide
            rn0 = pre_at(1u, xs - R - d - 1, e);
            ro0 = pre_at(1u, xs - R - d - 1, eo);
        }
        let dend = P.min_disp + i32(nd);
        // The left view of each column; the right view's remaining minima.
        // @finish
    }
}
