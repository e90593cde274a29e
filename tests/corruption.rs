//! Corrupted archives of every kind the pipeline writes (scene, surfels, direct, tree):
//! truncation at 200 offsets spread over each file and 10 000 random single-bit flips
//! (plus every bit of the header and section table), each opened the way the stages open
//! them. With the payload checksum every corruption must be a clean error that names the
//! file; with it skipped (`--no-checksum`) a flip in the payload may open, and what opens
//! is then used as the stages and `pbgi-dump` use it (views, column statistics, the tree's
//! deep validation, gathers, ray casts), all without a panic. A sample of each kind goes
//! through the real binaries, which must exit non-zero with one error line (or, told to
//! skip the checksum, succeed or fail cleanly), never panic. A header that declares a
//! payload far larger than the file is refused before anything is allocated.

mod common;
use common::*;
use pbgi_formats::container::{self, Archive, HEADER_SIZE, SECTION_ENTRY_SIZE, Scalar};
use pbgi_formats::direct_archive::DirectArchive;
use pbgi_formats::scene_archive::SceneArchive;
use pbgi_formats::surfels_archive::SurfelsArchive;
use pbgi_formats::tree_archive::TreeArchive;
use pbgi_formats::{OpenOptions, inspect};
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::os::unix::fs::FileExt;
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::{Path, PathBuf};

const TRUNCATIONS: usize = 200;
const FLIPS: usize = 10_000;
/// Corruptions of each kind that also go through the binaries.
const CLI_SAMPLES: usize = 20;

/// A known gap, in a file this test's author could not touch: `pbgi::raycast::
/// validate_nodes` does not check a BVH node's child metadata against its `imask`. A flip
/// there (scene.pbgi's `bvh_node` section, which only the payload checksum covers) opens
/// with `--no-checksum`, and ray traversal then indexes past the nodes (a panic in obvhs).
/// While this is true, exactly those panics are counted apart instead of failing; a
/// targeted check below fails as soon as `validate_nodes` refuses such a node, so that
/// this is set to false with the fix (and then guards it).
const KNOWN_BVH_METADATA_GAP: bool = false;

/// Records the largest single allocation made by each thread, so a test can show that an
/// absurd declared length was refused before anything of that size was allocated.
struct Tracking;

thread_local! {
    static LARGEST: Cell<usize> = const { Cell::new(0) };
}

fn track(size: usize) {
    let _ = LARGEST.try_with(|m| m.set(m.get().max(size)));
}

// SAFETY: forwards every call to the system allocator unchanged.
unsafe impl GlobalAlloc for Tracking {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        track(layout.size());
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        track(layout.size());
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        track(new_size);
        unsafe { System.realloc(ptr, layout, new_size) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static ALLOCATOR: Tracking = Tracking;

/// SplitMix64: a fixed seed gives the same corruptions on every run.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    fn below(&mut self, n: usize) -> usize {
        (self.next() % n as u64) as usize
    }
}

#[derive(Clone, Copy, Debug, PartialEq)]
enum Kind {
    Scene,
    Surfels,
    Direct,
    Tree,
}

impl Kind {
    const ALL: [Kind; 4] = [Kind::Scene, Kind::Surfels, Kind::Direct, Kind::Tree];

    fn file(self) -> &'static str {
        match self {
            Kind::Scene => "scene.pbgi",
            Kind::Surfels => "surfels.pbgi",
            Kind::Direct => "direct.pbgi",
            Kind::Tree => "tree.pbgi",
        }
    }
}

const SHOTS: &str = "[[shot]]\nname = \"tiny\"\neye = [0, 0, 3.9]\ntarget = [0, 0, 0]\nfov = 39.3\n\
width = 8\nheight = 8\nspp = 1\n";

/// A small bake of the Cornell box with a glossy wall (so direct.pbgi has incident
/// lobes), a point light and a sky besides the emissive quad (so every light variant is
/// stored), in `dir/out`; shots in `dir/shots.toml`.
fn baked_scene(dir: &Path) -> PathBuf {
    let scene = dir.join("scene");
    std::fs::create_dir_all(&scene).unwrap();
    for f in ["cornell-box.obj", "cornell-box.mtl"] {
        std::fs::copy(root().join("scenes/cornell-box").join(f), scene.join(f)).unwrap();
    }
    write(
        &scene,
        "scene.toml",
        "[[geometry]]\nobj = \"cornell-box.obj\"\n\n[materials.green]\nkind = \"glossy\"\n\
         reflectance = [0.1, 0.5, 0.1]\nspecular = [0.3, 0.3, 0.3]\nphong_exponent = 40\n\n\
         [[light]]\nkind = \"point\"\nposition = [0.2, 0.5, 0.3]\nintensity = [0.5, 0.5, 0.5]\n\n\
         [[light]]\nkind = \"sky\"\nradiance = [0.05, 0.05, 0.05]\n\n\
         [bake]\nsurfel_count = 1200\nlight_samples = 2\nsky_samples = 2\n\n\
         [gather]\nlight_samples = 1\nsky_samples = 1\nresolution = 8\n",
    );
    write(dir, "shots.toml", SHOTS);
    bake(dir, "scene/scene.toml", "out");
    dir.join("out")
}

/// The uncorrupted archives a kind's open is checked against (its inputs' fingerprints).
struct Inputs {
    scene: SceneArchive,
    surfels: SurfelsArchive,
}

/// Opens `path` as an archive of `kind` the way the stages do (container, kind
/// validation, the provenance check against the uncorrupted inputs), then, if it opened,
/// uses it the way the stages and `pbgi-dump` do. Returns the error message.
fn open_and_use(kind: Kind, path: &Path, inputs: &Inputs, verify_checksum: bool) -> Result<(), String> {
    let opts = OpenOptions { verify_checksum };
    let err = |e: pbgi_formats::ArchiveError| e.to_string();
    // pbgi-dump: the container alone, its summary and every column's statistics.
    let a = Archive::open(path, &opts).map_err(err)?;
    let _ = inspect::summarize(&a);
    for s in a.sections() {
        let _ = inspect::column_stats(&a, s);
        let _ = inspect::element(&a, s, 0);
        let _ = inspect::element(&a, s, s.count.saturating_sub(1));
    }
    let _ = (a.params(), a.creator(), a.creator_version(), a.provenance());
    drop(a);
    match kind {
        Kind::Scene => {
            let s = SceneArchive::open(path, &opts).map_err(err)?;
            let tris = s.triangles();
            let _ = pbgi::direct_light::LightSet::collect(tris, &s.materials, &s.lights);
            let caster = s.ray_caster();
            for d in directions() {
                let _ = caster.closest_hit(glam::Vec3::ZERO, d, f32::INFINITY);
                let _ = caster.surface_hit(glam::Vec3::new(0.1, 0.2, 0.3), d);
                let _ = caster.occluded(glam::Vec3::ZERO, d, 10.0);
            }
        }
        Kind::Surfels => {
            let s = SurfelsArchive::open(path, &opts).map_err(err)?;
            s.require_scene(&inputs.scene).map_err(err)?;
            let v = s.surfels();
            assert_eq!(v.position.len() as u64, s.info.count);
        }
        Kind::Direct => {
            let d = DirectArchive::open(path, &opts).map_err(err)?;
            d.require_inputs(&inputs.scene, &inputs.surfels).map_err(err)?;
            let v = d.view();
            if let Some(l) = v.lobes {
                for k in 0..l.surfel.len() {
                    for j in l.range(k) {
                        let _ = (l.light[j], l.direction[j], l.irradiance[j], l.solid_angle[j]);
                    }
                }
            }
        }
        Kind::Tree => {
            let t = TreeArchive::open(path, &opts).map_err(err)?;
            t.require_scene(&inputs.scene).map_err(err)?;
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
        }
    }
    Ok(())
}

fn directions() -> Vec<glam::Vec3> {
    let mut d = Vec::new();
    for x in [-1.0f32, 0.0, 1.0] {
        for y in [-1.0f32, 0.0, 1.0] {
            for z in [-1.0f32, 0.0, 1.0] {
                if (x, y, z) != (0.0, 0.0, 0.0) {
                    d.push(glam::Vec3::new(x, y, z).normalize());
                }
            }
        }
    }
    d
}

/// `open_and_use`, with a panic turned into `Err("PANIC: …")`.
fn guarded(kind: Kind, path: &Path, inputs: &Inputs, verify: bool) -> Result<(), String> {
    match catch_unwind(AssertUnwindSafe(|| open_and_use(kind, path, inputs, verify))) {
        Ok(r) => r,
        Err(p) => {
            let msg = p
                .downcast_ref::<String>()
                .cloned()
                .or_else(|| p.downcast_ref::<&str>().map(|s| s.to_string()))
                .unwrap_or_default();
            Err(format!("PANIC: {msg}"))
        }
    }
}

#[derive(Default, Debug)]
struct Counts {
    truncations: usize,
    flips: usize,
    header_flips: usize,
    /// Flips that opened with the checksum skipped (then were used without a panic).
    opened_unchecked: usize,
    /// Panics of the known gap ([`KNOWN_BVH_METADATA_GAP`]).
    known_gap: usize,
    cli: usize,
}

/// Every corruption of one kind through the library, then a sample through the binaries.
/// Returns what was tried and what was mishandled.
fn corrupt_kind(kind: Kind, baked: &Path, shots: &Path) -> (Counts, Vec<String>) {
    let work = tempfile::tempdir().unwrap();
    let pristine = std::fs::read(baked.join(kind.file())).unwrap();
    let inputs = Inputs {
        scene: SceneArchive::open(&baked.join("scene.pbgi"), &OpenOptions::default()).unwrap(),
        surfels: SurfelsArchive::open(&baked.join("surfels.pbgi"), &OpenOptions::default()).unwrap(),
    };
    let target = work.path().join(kind.file());
    std::fs::write(&target, &pristine).unwrap();
    guarded(kind, &target, &inputs, true).unwrap_or_else(|e| panic!("{kind:?}: the uncorrupted archive fails: {e}"));
    let mut rng = Rng(0x5EED_0000 + kind as u64);
    let mut counts = Counts::default();
    let mut failures = Vec::new();
    let names_file = |e: &str| e.contains(&*target.to_string_lossy()) && !e.starts_with("PANIC");
    let a = Archive::open(&baked.join(kind.file()), &OpenOptions::default()).unwrap();
    let floats: Vec<(usize, usize)> = a
        .sections()
        .iter()
        .filter(|s| s.scalar() == Some(Scalar::F32) && s.len > 0)
        .map(|s| (s.offset as usize, s.len as usize))
        .collect();
    let bvh = a.section("bvh_node").map_or(0..0, |s| s.offset as usize..(s.offset + s.len) as usize);
    drop(a);
    assert!(!floats.is_empty());
    assert_eq!(bvh.is_empty(), kind != Kind::Scene);

    // Truncation: one offset in each of 200 equal strata of the file.
    let len = pristine.len();
    for i in 0..TRUNCATIONS {
        let (lo, hi) = (i * len / TRUNCATIONS, ((i + 1) * len / TRUNCATIONS).max(i * len / TRUNCATIONS + 1));
        let cut = (lo + rng.below(hi - lo)).min(len - 1);
        std::fs::write(&target, &pristine[..cut]).unwrap();
        for verify in [true, false] {
            match guarded(kind, &target, &inputs, verify) {
                Err(e) if names_file(&e) => {}
                other => failures.push(format!("truncated to {cut} bytes (checksum {verify}): {other:?}")),
            }
        }
        counts.truncations += 1;
    }

    // Single-bit flips, in place in one file (restored after each open): every bit of
    // the header and section table, then 10 000 anywhere.
    std::fs::write(&target, &pristine).unwrap();
    let file = std::fs::OpenOptions::new().write(true).open(&target).unwrap();
    let section_count = u32::from_le_bytes(pristine[16..20].try_into().unwrap()) as usize;
    let table_end = HEADER_SIZE + section_count * SECTION_ENTRY_SIZE;
    let positions: Vec<(usize, u8)> = (0..table_end * 8)
        .map(|b| (b / 8, 1u8 << (b % 8)))
        .chain((0..FLIPS).map(|_| (rng.below(len), 1u8 << rng.below(8))))
        .collect();
    for (k, &(at, mask)) in positions.iter().enumerate() {
        file.write_at(&[pristine[at] ^ mask], at as u64).unwrap();
        match guarded(kind, &target, &inputs, true) {
            Err(e) if names_file(&e) => {}
            other => failures.push(format!("flip {mask:#04x} at byte {at} (checksum on): {other:?}")),
        }
        match guarded(kind, &target, &inputs, false) {
            Ok(()) => counts.opened_unchecked += 1,
            Err(e) if names_file(&e) => {}
            Err(e) if KNOWN_BVH_METADATA_GAP && e.starts_with("PANIC") && bvh.contains(&at) => counts.known_gap += 1,
            Err(e) => failures.push(format!("flip {mask:#04x} at byte {at} (checksum off): {e}")),
        }
        file.write_at(&pristine[at..at + 1], at as u64).unwrap();
        if k < table_end * 8 {
            counts.header_flips += 1;
        } else {
            counts.flips += 1;
        }
    }
    drop(file);
    assert!(std::fs::read(&target).unwrap() == pristine, "{kind:?}: the work copy was not restored");

    // Absurd sizes in an otherwise valid (resealed) header: refused, and nothing near
    // their size allocated.
    let header_field = |bytes: &mut Vec<u8>, at: usize, v: u64| {
        bytes[at..at + 8].copy_from_slice(&v.to_le_bytes());
        container::reseal(bytes);
    };
    let first_section_len = HEADER_SIZE + 24;
    for (what, at, value, expect) in [
        ("payload length", 32, 1u64 << 60, "the header declares"),
        ("payload length", 32, u64::MAX, "the header declares"),
        ("payload offset", 24, 1u64 << 60, "the header declares"),
        ("first section's length", first_section_len, 1u64 << 60, "lie outside the payload"),
    ] {
        let mut bytes = pristine.clone();
        header_field(&mut bytes, at, value);
        std::fs::write(&target, &bytes).unwrap();
        LARGEST.with(|m| m.set(0));
        let r = guarded(kind, &target, &inputs, true);
        let largest = LARGEST.with(Cell::get);
        match r {
            Err(e) if names_file(&e) && e.contains(expect) => {}
            other => failures.push(format!("{what} {value}: {other:?}")),
        }
        assert!(largest < 64 << 10, "{kind:?}: {what} {value}: an allocation of {largest} bytes before refusing");
    }

    // The known gap, targeted: the root's first non-internal child slot marked internal
    // without its imask bit, the checksums made to match.
    if kind == Kind::Scene {
        let mut bytes = pristine.clone();
        let root = &mut bytes[bvh.start..bvh.start + 80];
        let mut node: pbgi::raycast::CwBvhNode = bytemuck::pod_read_unaligned(root);
        let slot = (0..8).find(|s| node.imask & (1 << s) == 0).expect("the root has a leaf or empty slot");
        node.child_meta[slot] = 0b0011_1000 | slot as u8;
        root.copy_from_slice(bytemuck::bytes_of(&node));
        container::reseal(&mut bytes);
        std::fs::write(&target, &bytes).unwrap();
        let opened = SceneArchive::open(&target, &OpenOptions::default()).is_ok();
        if opened && !KNOWN_BVH_METADATA_GAP {
            failures.push("a BVH node whose child metadata contradicts its imask opens".into());
        } else if !opened && KNOWN_BVH_METADATA_GAP {
            failures.push(
                "validate_nodes now refuses a child slot that contradicts imask: set KNOWN_BVH_METADATA_GAP \
                 to false in tests/corruption.rs"
                    .into(),
            );
        }
    }

    // A sample through the binaries, in a stage folder holding every archive.
    let stage_dir = work.path().join("stage");
    std::fs::create_dir_all(&stage_dir).unwrap();
    for k in Kind::ALL {
        std::fs::copy(baked.join(k.file()), stage_dir.join(k.file())).unwrap();
    }
    let victim = stage_dir.join(kind.file());
    let victim_name = victim.to_string_lossy().into_owned();
    let out = work.path().join("o");
    for i in 0..CLI_SAMPLES {
        let mut bytes = pristine.clone();
        // 4 truncations, 10 flips anywhere, 6 flips in float columns with the checksum skipped.
        let unchecked = i >= 14;
        if i < 4 {
            bytes.truncate(rng.below(len));
        } else if !unchecked {
            let at = rng.below(len);
            bytes[at] ^= 1 << rng.below(8);
        } else {
            let (off, n) = floats[rng.below(floats.len())];
            let at = off + rng.below(n);
            bytes[at] ^= 1 << rng.below(8);
        }
        std::fs::write(&victim, &bytes).unwrap();
        std::fs::create_dir_all(&out).unwrap();
        let o = out.to_string_lossy().into_owned();
        let (shots, d) = (shots.to_string_lossy().into_owned(), stage_dir.to_string_lossy().into_owned());
        let direct_out = format!("{o}/direct.pbgi");
        let tree_out = format!("{o}/tree.pbgi");
        let mut args: Vec<&str> = match (kind, i % 2) {
            (_, 0) if !unchecked => vec!["pbgi-dump", "--check", &victim_name],
            (Kind::Scene | Kind::Surfels, _) => vec!["bake-direct", &d, "-o", &direct_out, "-q"],
            (Kind::Direct, _) => vec!["build-tree", &d, "-o", &tree_out, "-q"],
            (Kind::Tree, _) => vec!["gather", &d, "--shots", &shots, "-o", &o, "-q"],
        };
        if unchecked && i % 2 == 0 {
            // The checksum skipped, the float corruption reaches the consuming stage.
            args = match kind {
                Kind::Scene => vec!["gather", &d, "--shots", &shots, "-o", &o, "-q"],
                Kind::Surfels => vec!["build-tree", &d, "-o", &tree_out, "-q"],
                _ => args,
            };
        }
        if unchecked {
            args.push("--no-checksum");
        }
        let r = run(args[0], &args[1..], work.path());
        let what = format!("{kind:?} sample {i} `{}`", args.join(" "));
        assert!(!r.stderr.contains("panicked") && r.status != 101, "{what}: panic\n{}", r.stderr);
        if !unchecked {
            assert_clean_failure(&r, &victim_name, "");
        } else if r.status != 0 {
            assert_eq!(r.status, 1, "{what}: {}", r.stderr);
            let errors = r.stderr.lines().filter(|l| l.contains("error")).count();
            assert_eq!(errors, 1, "{what}: expected one error line:\n{}", r.stderr);
        }
        std::fs::remove_dir_all(&out).unwrap();
        counts.cli += 1;
    }

    (counts, failures)
}

#[test]
fn every_archive_kind_refuses_truncations_and_bit_flips_cleanly() {
    let d = tempfile::tempdir().unwrap();
    let baked = baked_scene(d.path());
    let shots = d.path().join("shots.toml");
    let started = std::time::Instant::now();
    // One thread per kind (they share nothing but the baked inputs, read only).
    let results: Vec<(Kind, Counts, Vec<String>, f64, u64)> = std::thread::scope(|s| {
        let handles: Vec<_> = Kind::ALL
            .iter()
            .map(|&kind| {
                let (baked, shots) = (&baked, &shots);
                s.spawn(move || {
                    let t = std::time::Instant::now();
                    let (c, f) = corrupt_kind(kind, baked, shots);
                    let bytes = std::fs::metadata(baked.join(kind.file())).unwrap().len();
                    (kind, c, f, t.elapsed().as_secs_f64(), bytes)
                })
            })
            .collect();
        handles.into_iter().map(|h| h.join().unwrap_or_else(|p| std::panic::resume_unwind(p))).collect()
    });
    let mut mishandled = Vec::new();
    for (kind, c, failures, secs, bytes) in &results {
        println!(
            "{:>12} ({bytes} B): {} truncations, {} random flips, {} header/table flips (each opened with and \
             without the checksum; {} opened unchecked and were used without a panic), {} through the binaries; \
             {secs:.1} s",
            kind.file(),
            c.truncations,
            c.flips,
            c.header_flips,
            c.opened_unchecked,
            c.cli
        );
        if c.known_gap > 0 {
            println!(
                "{:>12}: {} panics of the known BVH metadata gap (KNOWN_BVH_METADATA_GAP)",
                kind.file(),
                c.known_gap
            );
        }
        assert_eq!((c.truncations, c.flips, c.cli), (TRUNCATIONS, FLIPS, CLI_SAMPLES));
        assert!(c.header_flips >= HEADER_SIZE * 8);
        if !failures.is_empty() {
            mishandled.push(format!("{}: {} mishandled, the first:\n  {}", kind.file(), failures.len(), {
                failures.iter().take(10).cloned().collect::<Vec<_>>().join("\n  ")
            }));
        }
    }
    println!("all kinds: {:.1} s", started.elapsed().as_secs_f64());
    assert!(mishandled.is_empty(), "corruptions mishandled:\n{}", mishandled.join("\n"));
}
