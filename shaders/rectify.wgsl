// vigil.rectify — undistort + rectify both views of a stereo pair by a bilinear remap
// from fixed-point tables (source x, y in 1/32 px per output pixel, computed once per
// calibration by src/stereo/calib.rs). Integer weights (32 − fx)(32 − fy) … sum to 1024,
// so the CPU twin (src/cpu/rectify.rs) gives the same bytes. Taps outside the source are 0.
// One invocation per packed output word (4 pixels); gid.z = view (0 left, 1 right).
//
// Mirrors `RectUniform` in src/gpu/kernels/rectify.rs (8 × u32 = 32 bytes).
struct RectUniform {
    width: u32,
    height: u32,
    stride: u32,   // u32 words per packed row
    plane: u32,    // words per packed plane
    pad0: u32,
    pad1: u32,
    pad2: u32,
    pad3: u32,
}

@group(0) @binding(0) var<uniform> P: RectUniform;
@group(0) @binding(1) var<storage, read> raw: array<u32>;     // 2 packed planes
@group(0) @binding(2) var<storage, read> maps: array<i32>;    // lx, ly, rx, ry tables
@group(0) @binding(3) var<storage, read_write> dst: array<u32>; // 2 packed planes

fn tap(view: u32, x: i32, y: i32) -> u32 {
    if x < 0 || y < 0 || x >= i32(P.width) || y >= i32(P.height) {
        return 0u;
    }
    let ux = u32(x);
    return (raw[view * P.plane + u32(y) * P.stride + (ux >> 2u)] >> ((ux & 3u) * 8u)) & 0xffu;
}

@compute @workgroup_size(64, 1, 1)
fn rectify(@builtin(global_invocation_id) gid: vec3<u32>) {
    let wx = gid.x;
    let y = gid.y;
    let view = gid.z;
    if wx >= P.stride || y >= P.height {
        return;
    }
    let n = P.width * P.height;
    var out = 0u;
    for (var k = 0u; k < 4u; k++) {
        let x = wx * 4u + k;
        if x >= P.width {
            break;
        }
        let i = y * P.width + x;
        let mx = maps[(2u * view) * n + i];
        let my = maps[(2u * view + 1u) * n + i];
        let x0 = mx >> 5u;
        let y0 = my >> 5u;
        let fx = u32(mx & 31);
        let fy = u32(my & 31);
        let s = (32u - fx) * (32u - fy) * tap(view, x0, y0)
            + fx * (32u - fy) * tap(view, x0 + 1, y0)
            + (32u - fx) * fy * tap(view, x0, y0 + 1)
            + fx * fy * tap(view, x0 + 1, y0 + 1);
        out |= ((s + 512u) >> 10u) << (8u * k);
    }
    dst[view * P.plane + y * P.stride + wx] = out;
}
