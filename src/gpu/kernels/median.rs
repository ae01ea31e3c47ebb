//! `vigil.median`: generates shaders/median.wgsl for a window size from the selection table
//! in [`crate::cpu::median`], so the GPU and CPU run the same comparisons.

use crate::cpu::median::{selection, Selection};

/// WGSL source of the median kernel for window `k` (odd, 1..=15), common part included.
pub fn source(k: u32) -> String {
    let body =
        super::MEDIAN_WGSL.replace("const K: u32 = 3u; // @K", &format!("const K: u32 = {k}u;"));
    let mut code = String::new();
    match selection(k) {
        Selection::Network(net) => {
            for c in net {
                let (a, b) = (c.a, c.b);
                match (c.keep_min, c.keep_max) {
                    (true, true) => code.push_str(&format!(
                        "    {{ let t = min((*v)[{a}], (*v)[{b}]); (*v)[{b}] = max((*v)[{a}], (*v)[{b}]); (*v)[{a}] = t; }}\n"
                    )),
                    (true, false) => code.push_str(&format!("    (*v)[{a}] = min((*v)[{a}], (*v)[{b}]);\n")),
                    (false, true) => code.push_str(&format!("    (*v)[{b}] = max((*v)[{a}], (*v)[{b}]);\n")),
                    (false, false) => {}
                }
            }
        }
        Selection::Radix => {
            code.push_str(
                "    var prefix = 0u;\n    for (var bit = 7i; bit >= 0i; bit--) {\n        let cand = prefix | (1u << u32(bit));\n        var c = 0u;\n        for (var i = 0u; i < N; i++) {\n            c += select(0u, 1u, (*v)[i] < cand);\n        }\n        if c <= MID {\n            prefix = cand;\n        }\n    }\n    return prefix;\n",
            );
        }
    }
    super::with_common(&body.replace("    // @select\n", &code))
}
