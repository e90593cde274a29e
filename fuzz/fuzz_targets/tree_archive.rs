//! tree.pbgi: open and validate arbitrary bytes, then what pbgi-dump --check and gather
//! do with a tree: the deep validation, the outline, and gathers at two surfels.
#![no_main]
use libfuzzer_sys::fuzz_target;
use pbgi_formats::inspect;
use pbgi_formats::tree_archive::TreeArchive;

fuzz_target!(|data: &[u8]| {
    pbgi_fuzz::each_variant(data, |bytes| {
        let Some(a) = pbgi_fuzz::container(bytes) else { return };
        pbgi_fuzz::dump(&a);
        let Ok(t) = TreeArchive::open_archive(a) else { return };
        let v = t.view();
        let _ = pbgi::octree::validate(&v);
        let _ = inspect::tree_report(&t.archive, &v);
        let _ = inspect::tree_outline(&v, 3);
        if v.node_count() > 0 {
            let _ = inspect::node_rows(&v, v.node_count() - 1);
        }
        let tree = pbgi::gather::GatherTree::new(&v);
        let params = pbgi::gather::GatherParams { resolution: 4, ..Default::default() };
        let layout = pbgi::microbuffer::Layout::new(params.resolution);
        let mut mb = pbgi::microbuffer::Microbuffer::new(params.resolution);
        let mut stats = pbgi::gather::GatherStats::default();
        for s in [0, v.position.len() / 2] {
            if let (Some(&p), Some(&n)) = (v.position.get(s), v.normal.get(s)) {
                let _ = pbgi::gather::gather(&tree, &layout, &mut mb, p, n, &params, &mut stats);
            }
        }
    });
});
