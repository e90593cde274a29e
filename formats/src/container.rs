//! The archive container: one file per archive, read in place from a memory map.
//!
//! ```text
//! offset 0    Header (128 bytes, repr(C), little-endian)
//! offset 128  SectionEntry × section_count (48 bytes each)
//!             zero padding to a multiple of 64
//! payload     sections, each starting at a multiple of 64, zero padding between
//! ```
//!
//! Sections are either columns (arrays of `f32`/`u32`/`u64`/`u8` with 1–9 components per
//! element, cast with bytemuck) or structured metadata (an rkyv archive, validated with
//! bytecheck), or UTF-8 text. Two sections are in every archive: `params` (the stage's
//! parameters as text) and `provenance` (the archives and files it was made from).
//!
//! Opening checks, in order, each failure naming the file and the fix: the magic; the
//! kind and version (read from fixed offsets that no version moves); the header checksum
//! (XXH3-64 over the header and section table; the padding after it must be zero); the declared lengths against the file
//! length, before anything is allocated or sliced; the payload checksum (XXH3-64, which
//! can be skipped with [`OpenOptions::verify_checksum`]); every section's bounds and
//! alignment. Kind modules then validate their contents once.
//!
//! Writing is atomic: a temporary file `.NAME.XXXXXX.tmp` in the destination folder,
//! locked, written, flushed and synced, then renamed over the destination. A stage killed
//! midway leaves the previous archive (or none) and a temporary file no reader ever
//! opens; the next write of `NAME` removes such leftovers (those whose lock it can take,
//! so never a live writer's).

use crate::fingerprint::Fingerprint;
use bytemuck::{Pod, Zeroable};
use memmap2::Mmap;
use std::borrow::Cow;
use std::fmt;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use xxhash_rust::xxh3::{Xxh3, xxh3_64};

/// `\x89PBGI\r\n\x1a`: a non-ASCII first byte, then CR LF and ^Z, so text-mode
/// transfers and truncation to a text file are caught, as PNG's signature does.
pub const MAGIC: [u8; 8] = [0x89, b'P', b'B', b'G', b'I', b'\r', b'\n', 0x1a];
pub const HEADER_SIZE: usize = 128;
pub const SECTION_ENTRY_SIZE: usize = 48;
/// Every section starts at a multiple of this (rkyv needs 16; 64 keeps columns on
/// cache lines and lets them be uploaded as GPU buffers unchanged).
pub const SECTION_ALIGN: usize = 64;
/// Section tables longer than this are refused before reading them.
pub const MAX_SECTIONS: u32 = 4096;

/// The fixed file header. Field offsets of `magic`, `kind` and `format_version` never
/// change between versions, so any version can say what it is.
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable, PartialEq)]
pub struct Header {
    pub magic: [u8; 8],
    /// [`ArchiveKind`] as `u32`.
    pub kind: u32,
    /// Version of this kind's layout (container included); see [`ArchiveKind::version`].
    pub format_version: u32,
    pub section_count: u32,
    pub flags: u32,
    /// File offset of the first section (after the header, table and padding).
    pub payload_offset: u64,
    /// Bytes from `payload_offset` to the end of the file.
    pub payload_len: u64,
    /// XXH3-64 of the payload bytes.
    pub payload_checksum: u64,
    /// Fingerprint of the inputs and parameters this archive was made from.
    pub fingerprint: [u8; 16],
    /// Name of the creating stage, NUL-padded UTF-8.
    pub creator: [u8; 32],
    /// Version of the creating stage, NUL-padded UTF-8.
    pub creator_version: [u8; 16],
    pub reserved: [u8; 8],
    /// XXH3-64 of header bytes 0..120 followed by the section table.
    pub header_checksum: u64,
}

const _: () = assert!(std::mem::size_of::<Header>() == HEADER_SIZE);
const _: () = assert!(std::mem::offset_of!(Header, kind) == 8);
const _: () = assert!(std::mem::offset_of!(Header, format_version) == 12);
const _: () = assert!(std::mem::offset_of!(Header, header_checksum) == HEADER_SIZE - 8);

/// One entry of the section table.
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable, PartialEq)]
pub struct SectionEntry {
    /// NUL-padded ASCII name.
    pub name: [u8; 16],
    /// Absolute file offset, a multiple of [`SECTION_ALIGN`].
    pub offset: u64,
    /// Length in bytes.
    pub len: u64,
    /// Number of elements (columns) or 1 (metadata, text).
    pub count: u64,
    /// [`Scalar`] as `u16`.
    pub scalar: u16,
    /// Scalars per element (columns); 1 otherwise.
    pub components: u16,
    pub reserved: u32,
}

const _: () = assert!(std::mem::size_of::<SectionEntry>() == SECTION_ENTRY_SIZE);

impl SectionEntry {
    pub fn name(&self) -> &str {
        nul_padded_str(&self.name)
    }

    pub fn scalar(&self) -> Option<Scalar> {
        Scalar::from_u16(self.scalar)
    }
}

/// What a section holds.
#[repr(u16)]
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Scalar {
    F32 = 1,
    U32 = 2,
    U64 = 3,
    U8 = 4,
    /// UTF-8 text.
    Text = 5,
    /// An rkyv archive.
    Rkyv = 6,
}

impl Scalar {
    pub fn from_u16(v: u16) -> Option<Self> {
        Some(match v {
            1 => Scalar::F32,
            2 => Scalar::U32,
            3 => Scalar::U64,
            4 => Scalar::U8,
            5 => Scalar::Text,
            6 => Scalar::Rkyv,
            _ => return None,
        })
    }

    /// Bytes per scalar for column kinds, 1 for text and rkyv.
    pub fn size(self) -> usize {
        match self {
            Scalar::F32 | Scalar::U32 => 4,
            Scalar::U64 => 8,
            Scalar::U8 | Scalar::Text | Scalar::Rkyv => 1,
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Scalar::F32 => "f32",
            Scalar::U32 => "u32",
            Scalar::U64 => "u64",
            Scalar::U8 => "u8",
            Scalar::Text => "text",
            Scalar::Rkyv => "rkyv",
        }
    }

    pub fn is_column(self) -> bool {
        !matches!(self, Scalar::Text | Scalar::Rkyv)
    }
}

/// A Pod element type that can be stored as a column.
pub trait Column: Pod {
    const SCALAR: Scalar;
    const COMPONENTS: u16;
}

macro_rules! column {
    ($t:ty, $s:expr, $c:expr) => {
        impl Column for $t {
            const SCALAR: Scalar = $s;
            const COMPONENTS: u16 = $c;
        }
    };
}
column!(f32, Scalar::F32, 1);
column!(u32, Scalar::U32, 1);
column!(u64, Scalar::U64, 1);
column!(u8, Scalar::U8, 1);
column!([f32; 2], Scalar::F32, 2);
column!([f32; 3], Scalar::F32, 3);
column!([f32; 4], Scalar::F32, 4);
column!([u32; 2], Scalar::U32, 2);
column!([u32; 4], Scalar::U32, 4);
column!([f32; 9], Scalar::F32, 9);
column!([f32; 27], Scalar::F32, 27);
column!(glam::Vec2, Scalar::F32, 2);
column!(glam::Vec3, Scalar::F32, 3);
column!(glam::Vec4, Scalar::F32, 4);
column!([glam::Vec3; 3], Scalar::F32, 9);
column!([glam::Vec2; 3], Scalar::F32, 6);
// Opaque fixed-size records (a BVH node is 80 bytes).
column!([u8; 80], Scalar::U8, 80);
// 8-bit RGBA texels.
column!([u8; 4], Scalar::U8, 4);

/// The archive kinds of the pipeline (DESIGN.md §1).
#[repr(u32)]
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ArchiveKind {
    Scene = 1,
    Surfels = 2,
    Direct = 3,
    Tree = 4,
    Wavelets = 5,
    Bounces = 6,
}

impl ArchiveKind {
    pub const ALL: [ArchiveKind; 6] = [
        ArchiveKind::Scene,
        ArchiveKind::Surfels,
        ArchiveKind::Direct,
        ArchiveKind::Tree,
        ArchiveKind::Wavelets,
        ArchiveKind::Bounces,
    ];

    pub fn from_u32(v: u32) -> Option<Self> {
        Self::ALL.into_iter().find(|k| *k as u32 == v)
    }

    pub fn name(self) -> &'static str {
        match self {
            ArchiveKind::Scene => "scene",
            ArchiveKind::Surfels => "surfels",
            ArchiveKind::Direct => "direct",
            ArchiveKind::Tree => "tree",
            ArchiveKind::Wavelets => "wavelets",
            ArchiveKind::Bounces => "bounces",
        }
    }

    /// The stage that writes this kind, for "re-run X" hints.
    pub fn producer(self) -> &'static str {
        match self {
            ArchiveKind::Scene | ArchiveKind::Surfels => "surfelize",
            ArchiveKind::Direct => "bake-direct",
            ArchiveKind::Tree => "build-tree",
            ArchiveKind::Wavelets => "encode-wavelets",
            ArchiveKind::Bounces => "multibounce",
        }
    }

    /// The format version this build reads and writes. Bump it with any layout change;
    /// the layout tripwire test fails until you do.
    pub fn version(self) -> u32 {
        match self {
            ArchiveKind::Scene => crate::scene_archive::VERSION,
            ArchiveKind::Surfels => crate::surfels_archive::VERSION,
            ArchiveKind::Direct => crate::direct_archive::VERSION,
            ArchiveKind::Tree => crate::tree_archive::VERSION,
            _ => 1,
        }
    }
}

impl fmt::Display for ArchiveKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

#[derive(Debug, thiserror::Error)]
pub enum ArchiveError {
    #[error("{}: {error}", path.display())]
    Io { path: PathBuf, error: std::io::Error },
    #[error("{}: not a pbgi archive (no PBGI magic in the first bytes); give the .pbgi file a stage wrote", path.display())]
    BadMagic { path: PathBuf },
    #[error("{}: truncated: {len} bytes is shorter than the {HEADER_SIZE}-byte header; re-run the stage that wrote it", path.display())]
    TooShort { path: PathBuf, len: u64 },
    #[error("{}: unknown archive kind {code} (header corrupt, or written by a newer pbgi)", path.display())]
    UnknownKind { path: PathBuf, code: u32 },
    #[error("{}: is a {found} archive, but a {expected} archive is needed here (written by `{}`)", path.display(), expected.producer())]
    WrongKind { path: PathBuf, found: ArchiveKind, expected: ArchiveKind },
    #[error("{}: {kind} format version {found} is newer than this build reads ({supported}); update pbgi, or re-run `{}` with this build", path.display(), kind.producer())]
    NewerVersion { path: PathBuf, kind: ArchiveKind, found: u32, supported: u32 },
    #[error("{}: {kind} format version {found} is older than this build reads ({supported}); re-run `{}` to rebuild it", path.display(), kind.producer())]
    OlderVersion { path: PathBuf, kind: ArchiveKind, found: u32, supported: u32 },
    #[error("{}: header checksum mismatch: the header or section table is corrupt; re-run `{}` to rebuild it", path.display(), kind.map_or("the stage that wrote it", |k| k.producer()))]
    HeaderChecksum { path: PathBuf, kind: Option<ArchiveKind> },
    #[error("{}: the header declares {declared} bytes but the file has {actual} (truncated or appended to); re-run `{}` to rebuild it", path.display(), kind.producer())]
    LengthMismatch { path: PathBuf, kind: ArchiveKind, declared: u64, actual: u64 },
    #[error("{}: payload checksum mismatch (stored {stored:016x}, computed {computed:016x}): the data is corrupt; re-run `{}` to rebuild it", path.display(), kind.producer())]
    PayloadChecksum { path: PathBuf, kind: ArchiveKind, stored: u64, computed: u64 },
    #[error("{}: section `{section}`: {reason}", path.display())]
    BadSection { path: PathBuf, section: String, reason: String },
    #[error("{}: has no `{section}` section; re-run `{}` with this build", path.display(), kind.producer())]
    MissingSection { path: PathBuf, kind: ArchiveKind, section: String },
    #[error("{}: invalid contents: {reason}; re-run `{}` to rebuild it", path.display(), kind.producer())]
    Invalid { path: PathBuf, kind: ArchiveKind, reason: String },
    #[error("{}: was made from a different {input} than {}; re-run `{rebuild}` to rebuild it", path.display(), input_path.display())]
    Stale { path: PathBuf, input: String, input_path: PathBuf, rebuild: String },
    #[error("{}: cannot encode section `{section}`: {reason}", path.display())]
    Encode { path: PathBuf, section: String, reason: String },
}

/// Where an archive came from: the archives and files it was made from.
#[derive(Clone, Debug, PartialEq, rkyv::Archive, rkyv::Serialize, rkyv::Deserialize)]
pub struct Provenance {
    pub inputs: Vec<InputRecord>,
}

#[derive(Clone, Debug, PartialEq, rkyv::Archive, rkyv::Serialize, rkyv::Deserialize)]
pub struct InputRecord {
    /// What the input is to this stage: `scene`, `surfels`, `obj`, `scene.toml`, …
    pub role: String,
    /// The path it was read from, as given.
    pub path: String,
    /// Its fingerprint (an archive's header fingerprint, a file's content hash).
    pub fingerprint: [u8; 16],
}

impl Provenance {
    pub fn input(&self, role: &str) -> Option<&InputRecord> {
        self.inputs.iter().find(|i| i.role == role)
    }
}

struct PendingSection<'a> {
    name: String,
    scalar: Scalar,
    components: u16,
    count: u64,
    bytes: Cow<'a, [u8]>,
}

/// Builds an archive from borrowed columns and encoded metadata, then writes it
/// atomically (or returns its bytes, for tests).
pub struct ArchiveWriter<'a> {
    kind: ArchiveKind,
    format_version: u32,
    creator: String,
    creator_version: String,
    fingerprint: Fingerprint,
    sections: Vec<PendingSection<'a>>,
}

fn encode_name<const N: usize>(s: &str) -> [u8; N] {
    let mut out = [0u8; N];
    let b = s.as_bytes();
    let n = b.len().min(N);
    out[..n].copy_from_slice(&b[..n]);
    out
}

fn nul_padded_str(bytes: &[u8]) -> &str {
    let end = bytes.iter().position(|&b| b == 0).unwrap_or(bytes.len());
    std::str::from_utf8(&bytes[..end]).unwrap_or("<invalid utf-8>")
}

fn align_up(x: usize, a: usize) -> usize {
    x.div_ceil(a) * a
}

impl<'a> ArchiveWriter<'a> {
    /// A writer for `kind` at this build's version, with the `params` and `provenance`
    /// sections every archive carries.
    pub fn new(
        kind: ArchiveKind,
        creator: &str,
        creator_version: &str,
        fingerprint: Fingerprint,
        params: &str,
        provenance: &Provenance,
    ) -> Result<Self, ArchiveError> {
        let mut w = ArchiveWriter {
            kind,
            format_version: kind.version(),
            creator: creator.to_owned(),
            creator_version: creator_version.to_owned(),
            fingerprint,
            sections: Vec::new(),
        };
        w.text("params", params);
        w.meta("provenance", provenance)?;
        Ok(w)
    }

    /// Overrides the format version (tests of version handling only).
    pub fn with_format_version(mut self, v: u32) -> Self {
        self.format_version = v;
        self
    }

    fn push(&mut self, name: &str, scalar: Scalar, components: u16, count: u64, bytes: Cow<'a, [u8]>) {
        assert!(name.len() <= 16 && name.is_ascii(), "section name {name:?} must be ASCII of at most 16 bytes");
        assert!(!self.sections.iter().any(|s| s.name == name), "section {name:?} added twice");
        self.sections.push(PendingSection { name: name.to_owned(), scalar, components, count, bytes });
    }

    /// Adds a column borrowed from the caller (no copy).
    pub fn column<T: Column>(&mut self, name: &str, data: &'a [T]) {
        self.push(name, T::SCALAR, T::COMPONENTS, data.len() as u64, Cow::Borrowed(bytemuck::cast_slice(data)));
    }

    /// A column assembled for the archive (copied, not borrowed).
    pub fn column_owned<T: Column>(&mut self, name: &str, data: &[T]) {
        self.push(name, T::SCALAR, T::COMPONENTS, data.len() as u64, Cow::Owned(bytemuck::cast_slice(data).to_vec()));
    }

    pub fn text(&mut self, name: &str, text: &str) {
        self.push(name, Scalar::Text, 1, 1, Cow::Owned(text.as_bytes().to_vec()));
    }

    /// Adds structured metadata, encoded with rkyv.
    pub fn meta<T>(&mut self, name: &str, value: &T) -> Result<(), ArchiveError>
    where
        T: for<'b> rkyv::Serialize<
                rkyv::api::high::HighSerializer<
                    rkyv::util::AlignedVec,
                    rkyv::ser::allocator::ArenaHandle<'b>,
                    rkyv::rancor::BoxedError,
                >,
            >,
    {
        let bytes = rkyv::to_bytes::<rkyv::rancor::BoxedError>(value).map_err(|e| ArchiveError::Encode {
            path: PathBuf::new(),
            section: name.to_owned(),
            reason: e.to_string(),
        })?;
        self.push(name, Scalar::Rkyv, 1, 1, Cow::Owned(bytes.to_vec()));
        Ok(())
    }

    /// Header and section table for the current sections.
    fn layout(&self) -> (Header, Vec<SectionEntry>, u64) {
        let table_end = HEADER_SIZE + self.sections.len() * SECTION_ENTRY_SIZE;
        let payload_offset = align_up(table_end, SECTION_ALIGN);
        let mut offset = payload_offset;
        let mut table = Vec::with_capacity(self.sections.len());
        for s in &self.sections {
            table.push(SectionEntry {
                name: encode_name(&s.name),
                offset: offset as u64,
                len: s.bytes.len() as u64,
                count: s.count,
                scalar: s.scalar as u16,
                components: s.components,
                reserved: 0,
            });
            offset = align_up(offset + s.bytes.len(), SECTION_ALIGN);
        }
        let file_len = offset as u64;
        let header = Header {
            magic: MAGIC,
            kind: self.kind as u32,
            format_version: self.format_version,
            section_count: self.sections.len() as u32,
            flags: 0,
            payload_offset: payload_offset as u64,
            payload_len: file_len - payload_offset as u64,
            payload_checksum: 0,
            fingerprint: self.fingerprint.0,
            creator: encode_name(&self.creator),
            creator_version: encode_name(&self.creator_version),
            reserved: [0; 8],
            header_checksum: 0,
        };
        (header, table, file_len)
    }

    /// Streams the archive to `out`: payload checksum first (one pass over the borrowed
    /// columns), then header, table and sections.
    fn write_to(&self, out: &mut impl Write) -> std::io::Result<u64> {
        let (mut header, table, file_len) = self.layout();
        let mut hasher = Xxh3::new();
        let zeros = [0u8; SECTION_ALIGN];
        let mut pos = header.payload_offset as usize;
        for (s, e) in self.sections.iter().zip(&table) {
            hasher.update(&s.bytes);
            let end = e.offset as usize + s.bytes.len();
            let pad = align_up(end, SECTION_ALIGN) - end;
            hasher.update(&zeros[..pad]);
            pos = end + pad;
        }
        debug_assert_eq!(pos as u64, file_len);
        header.payload_checksum = hasher.digest();
        header.header_checksum = header_checksum(&header, bytemuck::cast_slice(&table));

        out.write_all(bytemuck::bytes_of(&header))?;
        out.write_all(bytemuck::cast_slice(&table))?;
        let table_end = HEADER_SIZE + table.len() * SECTION_ENTRY_SIZE;
        out.write_all(&zeros[..header.payload_offset as usize - table_end])?;
        for (s, e) in self.sections.iter().zip(&table) {
            out.write_all(&s.bytes)?;
            let end = e.offset as usize + s.bytes.len();
            out.write_all(&zeros[..align_up(end, SECTION_ALIGN) - end])?;
        }
        Ok(file_len)
    }

    /// The archive as bytes (tests, the layout tripwire).
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut v = Vec::new();
        self.write_to(&mut v).expect("writing to a Vec cannot fail");
        v
    }

    /// Writes the archive to `path` atomically; returns the file size.
    pub fn write_atomic(&self, path: &Path) -> Result<u64, ArchiveError> {
        let io = |error| ArchiveError::Io { path: path.to_owned(), error };
        let dir = match path.parent() {
            Some(d) if !d.as_os_str().is_empty() => d.to_owned(),
            _ => PathBuf::from("."),
        };
        std::fs::create_dir_all(&dir).map_err(io)?;
        let file_name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
        let prefix = format!(".{file_name}.");
        remove_stale_temporaries(&dir, &prefix);
        let tmp = loop {
            let mut builder = tempfile::Builder::new();
            builder.prefix(&prefix).suffix(TEMP_SUFFIX).rand_bytes(TEMP_RAND_LEN);
            // tempfile creates 0600 files and the rename keeps the mode; an archive is
            // shared data (a bake read by every shot's render), so 0666 less the umask.
            #[cfg(unix)]
            {
                use std::os::unix::fs::PermissionsExt;
                builder.permissions(std::fs::Permissions::from_mode(0o666));
            }
            let tmp = builder.tempfile_in(&dir).map_err(io)?;
            // Locked until this process exits or drops it, so that another writer's
            // clean-up leaves it alone. Best effort: where the file system has no locks,
            // nobody can lock it to remove it either.
            let _ = tmp.as_file().lock();
            // Another writer may have removed it between its creation and our lock.
            if is_same_file(tmp.path(), tmp.as_file()) {
                break tmp;
            }
        };
        let mut out = BufWriter::with_capacity(1 << 20, tmp.as_file());
        let len = self.write_to(&mut out).map_err(io)?;
        out.flush().map_err(io)?;
        drop(out);
        tmp.as_file().sync_all().map_err(io)?;
        tmp.persist(path).map_err(|e| io(e.error))?;
        Ok(len)
    }
}

const TEMP_SUFFIX: &str = ".tmp";
const TEMP_RAND_LEN: usize = 6;

/// Removes the temporaries `PREFIX` + 6 random alphanumerics + `.tmp` in `dir` that a
/// killed writer left behind. A live writer holds a lock on its temporary, so only those
/// whose lock can be taken (their writer is gone) are removed; errors are ignored (an
/// unremovable temporary is harmless: no reader opens it and new names are random).
fn remove_stale_temporaries(dir: &Path, prefix: &str) {
    let Ok(entries) = std::fs::read_dir(dir) else { return };
    for entry in entries.flatten() {
        let name = entry.file_name();
        let Some(name) = name.to_str() else { continue };
        let Some(middle) = name.strip_prefix(prefix).and_then(|r| r.strip_suffix(TEMP_SUFFIX)) else {
            continue;
        };
        if middle.len() != TEMP_RAND_LEN || !middle.bytes().all(|b| b.is_ascii_alphanumeric()) {
            continue;
        }
        let path = entry.path();
        let Ok(file) = File::open(&path) else { continue };
        if file.try_lock().is_ok() && is_same_file(&path, &file) {
            let _ = std::fs::remove_file(&path);
        }
    }
}

/// Whether `path` still names the open `file` (not removed or replaced meanwhile).
#[cfg(unix)]
fn is_same_file(path: &Path, file: &File) -> bool {
    use std::os::unix::fs::MetadataExt;
    match (std::fs::symlink_metadata(path), file.metadata()) {
        (Ok(a), Ok(b)) => a.dev() == b.dev() && a.ino() == b.ino(),
        _ => false,
    }
}

#[cfg(not(unix))]
fn is_same_file(path: &Path, _file: &File) -> bool {
    path.exists()
}

/// Recomputes the payload and header checksums of an archive held in memory, in place,
/// so that deliberately corrupted bytes get past both checksums to the structural
/// checks behind them (corruption tests, fuzz targets). Leaves `bytes` as they are where
/// the header or section table does not fit; a payload offset past the end leaves the
/// payload checksum alone.
#[doc(hidden)]
pub fn reseal(bytes: &mut [u8]) {
    if bytes.len() < HEADER_SIZE {
        return;
    }
    let mut h: Header = bytemuck::pod_read_unaligned(&bytes[..HEADER_SIZE]);
    let table_end = (h.section_count as usize).saturating_mul(SECTION_ENTRY_SIZE).saturating_add(HEADER_SIZE);
    if table_end > bytes.len() {
        return;
    }
    if let Some(payload) = usize::try_from(h.payload_offset).ok().and_then(|o| bytes.get(o..)) {
        h.payload_checksum = xxh3_64(payload);
    }
    h.header_checksum = header_checksum(&h, &bytes[HEADER_SIZE..table_end]);
    bytes[..HEADER_SIZE].copy_from_slice(bytemuck::bytes_of(&h));
}

fn header_checksum(header: &Header, table: &[u8]) -> u64 {
    let mut h = Xxh3::new();
    h.update(&bytemuck::bytes_of(header)[..HEADER_SIZE - 8]);
    h.update(table);
    h.digest()
}

/// How to open an archive.
#[derive(Clone, Copy, Debug)]
pub struct OpenOptions {
    /// Hash the whole payload and compare with the stored checksum (one read of the
    /// file). Off, opening costs a few microseconds whatever the size, and corrupt float
    /// data reads as whatever values it holds; structure is validated either way.
    pub verify_checksum: bool,
}

impl Default for OpenOptions {
    fn default() -> Self {
        OpenOptions { verify_checksum: true }
    }
}

/// An open, validated archive backed by a read-only memory map.
pub struct Archive {
    path: PathBuf,
    map: Mmap,
    header: Header,
    sections: Vec<SectionEntry>,
    kind: ArchiveKind,
    provenance: Provenance,
}

impl fmt::Debug for Archive {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Archive").field("path", &self.path).field("kind", &self.kind).finish()
    }
}

impl Archive {
    /// Opens an archive of the expected kind.
    pub fn open_kind(path: &Path, expected: ArchiveKind, opts: &OpenOptions) -> Result<Self, ArchiveError> {
        let a = Self::open(path, opts)?;
        if a.kind != expected {
            return Err(ArchiveError::WrongKind { path: path.to_owned(), found: a.kind, expected });
        }
        Ok(a)
    }

    /// Opens an archive of any kind this build reads.
    pub fn open(path: &Path, opts: &OpenOptions) -> Result<Self, ArchiveError> {
        let io = |error| ArchiveError::Io { path: path.to_owned(), error };
        let file = File::open(path).map_err(io)?;
        let file_len = file.metadata().map_err(io)?.len();
        if file_len < MAGIC.len() as u64 {
            return Err(ArchiveError::TooShort { path: path.to_owned(), len: file_len });
        }
        // SAFETY: the mapping is read-only and pbgi never modifies an archive in place
        // (writers rename a new file over the old one, which leaves this mapping intact).
        // A foreign process truncating the file while mapped is outside what we defend.
        let map = unsafe { Mmap::map(&file) }.map_err(io)?;
        Self::from_map(path.to_owned(), map, opts)
    }

    /// Opens an archive held in memory (fuzzing, tests); `path` only names it in errors.
    pub fn from_bytes(path: &Path, bytes: &[u8], opts: &OpenOptions) -> Result<Self, ArchiveError> {
        if bytes.len() < MAGIC.len() {
            return Err(ArchiveError::TooShort { path: path.to_owned(), len: bytes.len() as u64 });
        }
        let io = |error| ArchiveError::Io { path: path.to_owned(), error };
        let mut map = memmap2::MmapOptions::new().len(bytes.len()).map_anon().map_err(io)?;
        map.copy_from_slice(bytes);
        Self::from_map(path.to_owned(), map.make_read_only().map_err(io)?, opts)
    }

    fn from_map(path: PathBuf, map: Mmap, opts: &OpenOptions) -> Result<Self, ArchiveError> {
        let bytes: &[u8] = &map;
        let file_len = bytes.len() as u64;
        if bytes[..MAGIC.len()] != MAGIC {
            return Err(ArchiveError::BadMagic { path });
        }
        if bytes.len() < HEADER_SIZE {
            return Err(ArchiveError::TooShort { path, len: file_len });
        }
        let header: Header = bytemuck::pod_read_unaligned(&bytes[..HEADER_SIZE]);
        // The table is only checksummed if it lies inside the file.
        let table_len = (header.section_count as usize).saturating_mul(SECTION_ENTRY_SIZE);
        let header_ok = header.section_count <= MAX_SECTIONS
            && HEADER_SIZE + table_len <= bytes.len()
            && header_checksum(&header, &bytes[HEADER_SIZE..HEADER_SIZE + table_len]) == header.header_checksum;
        let Some(kind) = ArchiveKind::from_u32(header.kind) else {
            return Err(if header_ok {
                ArchiveError::UnknownKind { path, code: header.kind }
            } else {
                ArchiveError::HeaderChecksum { path, kind: None }
            });
        };
        let supported = kind.version();
        if header.format_version > supported {
            // A newer layout may checksum its header differently; say what it claims.
            return Err(ArchiveError::NewerVersion { path, kind, found: header.format_version, supported });
        }
        if !header_ok {
            return Err(ArchiveError::HeaderChecksum { path, kind: Some(kind) });
        }
        if header.format_version < supported {
            return Err(ArchiveError::OlderVersion { path, kind, found: header.format_version, supported });
        }
        let declared = header.payload_offset.checked_add(header.payload_len);
        if declared != Some(file_len) {
            return Err(ArchiveError::LengthMismatch {
                path,
                kind,
                declared: declared.unwrap_or(u64::MAX),
                actual: file_len,
            });
        }
        let table_end = (HEADER_SIZE + table_len) as u64;
        if header.payload_offset < table_end || !header.payload_offset.is_multiple_of(SECTION_ALIGN as u64) {
            return Err(ArchiveError::Invalid {
                path,
                kind,
                reason: format!("payload offset {} does not follow the section table", header.payload_offset),
            });
        }
        if bytes[table_end as usize..header.payload_offset as usize].iter().any(|&b| b != 0) {
            return Err(ArchiveError::HeaderChecksum { path, kind: Some(kind) });
        }
        if opts.verify_checksum {
            let computed = xxh3_64(&bytes[header.payload_offset as usize..]);
            if computed != header.payload_checksum {
                return Err(ArchiveError::PayloadChecksum { path, kind, stored: header.payload_checksum, computed });
            }
        }
        let sections: Vec<SectionEntry> = bytes[HEADER_SIZE..HEADER_SIZE + table_len]
            .chunks_exact(SECTION_ENTRY_SIZE)
            .map(bytemuck::pod_read_unaligned)
            .collect();
        for s in &sections {
            let bad =
                |reason: String| ArchiveError::BadSection { path: path.clone(), section: s.name().to_owned(), reason };
            let Some(scalar) = s.scalar() else {
                return Err(bad(format!("unknown element type {}", s.scalar)));
            };
            let end = s.offset.checked_add(s.len);
            if s.offset < header.payload_offset || end.is_none_or(|e| e > file_len) {
                return Err(bad(format!("bytes {}..+{} lie outside the payload", s.offset, s.len)));
            }
            if s.offset % SECTION_ALIGN as u64 != 0 {
                return Err(bad(format!("offset {} is not {SECTION_ALIGN}-byte aligned", s.offset)));
            }
            if scalar.is_column() {
                let elem = scalar.size() as u64 * u64::from(s.components);
                if s.components == 0 || s.count.checked_mul(elem) != Some(s.len) {
                    return Err(bad(format!(
                        "{} elements of {} × {} do not fill {} bytes",
                        s.count,
                        s.components,
                        scalar.name(),
                        s.len
                    )));
                }
            }
        }
        let mut archive = Archive { path, map, header, sections, kind, provenance: Provenance { inputs: vec![] } };
        archive.provenance = archive.meta_owned::<Provenance>("provenance")?;
        if archive.text("params").is_err() {
            return Err(ArchiveError::MissingSection { path: archive.path.clone(), kind, section: "params".into() });
        }
        Ok(archive)
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    pub fn kind(&self) -> ArchiveKind {
        self.kind
    }

    pub fn header(&self) -> &Header {
        &self.header
    }

    pub fn fingerprint(&self) -> Fingerprint {
        Fingerprint(self.header.fingerprint)
    }

    pub fn creator(&self) -> &str {
        nul_padded_str(&self.header.creator)
    }

    pub fn creator_version(&self) -> &str {
        nul_padded_str(&self.header.creator_version)
    }

    pub fn file_len(&self) -> u64 {
        self.map.len() as u64
    }

    pub fn sections(&self) -> &[SectionEntry] {
        &self.sections
    }

    pub fn provenance(&self) -> &Provenance {
        &self.provenance
    }

    /// The parameters the creating stage ran with, as text.
    pub fn params(&self) -> &str {
        self.text("params").unwrap_or("")
    }

    pub fn section(&self, name: &str) -> Option<&SectionEntry> {
        self.sections.iter().find(|s| s.name() == name)
    }

    fn require(&self, name: &str) -> Result<&SectionEntry, ArchiveError> {
        self.section(name).ok_or_else(|| ArchiveError::MissingSection {
            path: self.path.clone(),
            kind: self.kind,
            section: name.to_owned(),
        })
    }

    /// Raw bytes of a section (bounds were checked on open).
    pub fn section_bytes(&self, s: &SectionEntry) -> &[u8] {
        &self.map[s.offset as usize..(s.offset + s.len) as usize]
    }

    fn bad_section(&self, name: &str, reason: String) -> ArchiveError {
        ArchiveError::BadSection { path: self.path.clone(), section: name.to_owned(), reason }
    }

    /// A column, borrowed from the map.
    pub fn column<T: Column>(&self, name: &str) -> Result<&[T], ArchiveError> {
        let s = self.require(name)?;
        if s.scalar() != Some(T::SCALAR) || s.components != T::COMPONENTS {
            return Err(self.bad_section(
                name,
                format!(
                    "holds {} × {}, expected {} × {}",
                    s.components,
                    s.scalar().map_or("?", Scalar::name),
                    T::COMPONENTS,
                    T::SCALAR.name()
                ),
            ));
        }
        bytemuck::try_cast_slice(self.section_bytes(s)).map_err(|e| self.bad_section(name, format!("{e:?}")))
    }

    pub fn text(&self, name: &str) -> Result<&str, ArchiveError> {
        let s = self.require(name)?;
        if s.scalar() != Some(Scalar::Text) {
            return Err(self.bad_section(name, "is not text".into()));
        }
        std::str::from_utf8(self.section_bytes(s)).map_err(|e| self.bad_section(name, e.to_string()))
    }

    /// Structured metadata, validated by bytecheck and borrowed from the map.
    pub fn meta<T>(&self, name: &str) -> Result<&T::Archived, ArchiveError>
    where
        T: rkyv::Archive,
        T::Archived: for<'b> rkyv::bytecheck::CheckBytes<rkyv::api::high::HighValidator<'b, rkyv::rancor::BoxedError>>,
    {
        let s = self.require(name)?;
        if s.scalar() != Some(Scalar::Rkyv) {
            return Err(self.bad_section(name, "is not rkyv metadata".into()));
        }
        rkyv::access::<T::Archived, rkyv::rancor::BoxedError>(self.section_bytes(s))
            .map_err(|e| self.bad_section(name, format!("fails validation: {e}")))
    }

    /// Structured metadata, validated and deserialized (for small metadata).
    pub fn meta_owned<T>(&self, name: &str) -> Result<T, ArchiveError>
    where
        T: rkyv::Archive,
        T::Archived: for<'b> rkyv::bytecheck::CheckBytes<rkyv::api::high::HighValidator<'b, rkyv::rancor::BoxedError>>
            + rkyv::Deserialize<T, rkyv::api::high::HighDeserializer<rkyv::rancor::BoxedError>>,
    {
        let archived = self.meta::<T>(name)?;
        rkyv::deserialize::<T, rkyv::rancor::BoxedError>(archived)
            .map_err(|e| self.bad_section(name, format!("cannot be decoded: {e}")))
    }

    /// Hashes the payload and compares with the stored checksum (for `--check` after an
    /// open that skipped it).
    pub fn verify_payload(&self) -> Result<(), ArchiveError> {
        let computed = xxh3_64(&self.map[self.header.payload_offset as usize..]);
        if computed != self.header.payload_checksum {
            return Err(ArchiveError::PayloadChecksum {
                path: self.path.clone(),
                kind: self.kind,
                stored: self.header.payload_checksum,
                computed,
            });
        }
        Ok(())
    }

    /// An error about this archive's contents.
    pub fn invalid(&self, reason: impl Into<String>) -> ArchiveError {
        ArchiveError::Invalid { path: self.path.clone(), kind: self.kind, reason: reason.into() }
    }

    /// Refuses this archive unless its provenance records `input` (an archive this one
    /// was made from, under `role`) by fingerprint.
    pub fn require_input(&self, role: &str, input: &Archive, rebuild: &str) -> Result<(), ArchiveError> {
        match self.provenance.input(role) {
            Some(rec) if rec.fingerprint == input.fingerprint().0 => Ok(()),
            _ => Err(ArchiveError::Stale {
                path: self.path.clone(),
                input: format!("{role} archive"),
                input_path: input.path.clone(),
                rebuild: rebuild.to_owned(),
            }),
        }
    }
}

/// Name of the creating stage as stored: the binary name.
pub fn creator_version() -> &'static str {
    env!("CARGO_PKG_VERSION")
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample(fp: u8) -> Vec<u8> {
        let positions = [[1.0f32, 2.0, 3.0], [4.0, 5.0, 6.0]];
        let ids = [7u32, 8];
        let prov = Provenance {
            inputs: vec![InputRecord { role: "scene".into(), path: "x.pbgi".into(), fingerprint: [fp; 16] }],
        };
        let mut w = ArchiveWriter::new(ArchiveKind::Surfels, "test", "0", Fingerprint([fp; 16]), "a=1", &prov).unwrap();
        w.column("position", &positions);
        w.column("id", &ids);
        w.to_bytes()
    }

    fn open_bytes(bytes: &[u8], opts: &OpenOptions) -> Result<Archive, ArchiveError> {
        Archive::from_bytes(Path::new("a.pbgi"), bytes, opts)
    }

    #[test]
    fn round_trip() {
        let bytes = sample(3);
        assert_eq!(bytes.len() % SECTION_ALIGN, 0);
        let a = open_bytes(&bytes, &OpenOptions::default()).unwrap();
        assert_eq!(a.kind(), ArchiveKind::Surfels);
        assert_eq!(a.params(), "a=1");
        assert_eq!(a.creator(), "test");
        assert_eq!(a.column::<[f32; 3]>("position").unwrap(), &[[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]]);
        assert_eq!(a.column::<u32>("id").unwrap(), &[7, 8]);
        assert!(matches!(a.column::<f32>("id"), Err(ArchiveError::BadSection { .. })));
        assert!(matches!(a.column::<u32>("nope"), Err(ArchiveError::MissingSection { .. })));
        assert_eq!(a.provenance().input("scene").unwrap().fingerprint, [3; 16]);
        for s in a.sections() {
            assert_eq!(s.offset % SECTION_ALIGN as u64, 0);
        }
    }

    #[test]
    fn every_truncation_is_a_clean_error() {
        let bytes = sample(1);
        for len in 0..bytes.len() {
            let err = open_bytes(&bytes[..len], &OpenOptions::default()).unwrap_err();
            let msg = err.to_string();
            assert!(msg.contains("a.pbgi"), "{msg}");
        }
    }

    #[test]
    fn every_single_bit_flip_is_caught() {
        let bytes = sample(2);
        for byte in 0..bytes.len() {
            for bit in 0..8 {
                let mut b = bytes.clone();
                b[byte] ^= 1 << bit;
                assert!(open_bytes(&b, &OpenOptions::default()).is_err(), "flip at byte {byte} bit {bit} accepted");
            }
        }
    }

    #[test]
    fn versions_are_named() {
        let prov = Provenance { inputs: vec![] };
        let w = ArchiveWriter::new(ArchiveKind::Scene, "t", "0", Fingerprint::default(), "", &prov)
            .unwrap()
            .with_format_version(ArchiveKind::Scene.version() + 1);
        let err = open_bytes(&w.to_bytes(), &OpenOptions::default()).unwrap_err();
        assert!(matches!(err, ArchiveError::NewerVersion { .. }), "{err}");
        assert!(err.to_string().contains("newer"));
    }

    #[test]
    fn a_huge_declared_length_is_refused_before_use() {
        let mut bytes = sample(4);
        let mut h: Header = bytemuck::pod_read_unaligned(&bytes[..HEADER_SIZE]);
        h.payload_len = u64::MAX / 2;
        let table_len = h.section_count as usize * SECTION_ENTRY_SIZE;
        h.header_checksum = header_checksum(&h, &bytes[HEADER_SIZE..HEADER_SIZE + table_len]);
        bytes[..HEADER_SIZE].copy_from_slice(bytemuck::bytes_of(&h));
        let err = open_bytes(&bytes, &OpenOptions::default()).unwrap_err();
        assert!(matches!(err, ArchiveError::LengthMismatch { .. }), "{err}");
    }

    #[test]
    fn wrong_kind_names_the_producer() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("s.pbgi");
        std::fs::write(&p, sample(5)).unwrap();
        let err = Archive::open_kind(&p, ArchiveKind::Scene, &OpenOptions::default()).unwrap_err();
        assert!(err.to_string().contains("is a surfels archive"), "{err}");
        assert!(err.to_string().contains("surfelize"), "{err}");
    }

    #[test]
    fn atomic_write_replaces_and_leaves_no_temporary() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("x.pbgi");
        let prov = Provenance { inputs: vec![] };
        let data = [1u32, 2, 3];
        let mut w = ArchiveWriter::new(ArchiveKind::Surfels, "t", "0", Fingerprint::default(), "", &prov).unwrap();
        w.column("id", &data);
        w.write_atomic(&p).unwrap();
        w.write_atomic(&p).unwrap();
        let names: Vec<_> = std::fs::read_dir(dir.path()).unwrap().map(|e| e.unwrap().file_name()).collect();
        assert_eq!(names, vec![std::ffi::OsString::from("x.pbgi")]);
        assert_eq!(Archive::open(&p, &OpenOptions::default()).unwrap().column::<u32>("id").unwrap(), &data);
    }

    #[test]
    fn a_write_removes_stale_temporaries_of_its_name_only() {
        let dir = tempfile::tempdir().unwrap();
        let name = |n: &str| dir.path().join(n);
        // A killed writer's leftover, a live writer's (locked) temporary, and files that
        // only look alike.
        for n in [".x.pbgi.abc123.tmp", ".x.pbgi.live01.tmp", ".x.pbgi.abc1234.tmp", ".y.pbgi.abc123.tmp", "x.tmp"] {
            std::fs::write(name(n), b"partial").unwrap();
        }
        let live = File::open(name(".x.pbgi.live01.tmp")).unwrap();
        live.lock().unwrap();
        let prov = Provenance { inputs: vec![] };
        let w = ArchiveWriter::new(ArchiveKind::Surfels, "t", "0", Fingerprint::default(), "", &prov).unwrap();
        w.write_atomic(&name("x.pbgi")).unwrap();
        let mut names: Vec<_> =
            std::fs::read_dir(dir.path()).unwrap().map(|e| e.unwrap().file_name().into_string().unwrap()).collect();
        names.sort();
        assert_eq!(names, [".x.pbgi.abc1234.tmp", ".x.pbgi.live01.tmp", ".y.pbgi.abc123.tmp", "x.pbgi", "x.tmp"]);
        drop(live);
        w.write_atomic(&name("x.pbgi")).unwrap();
        assert!(!name(".x.pbgi.live01.tmp").exists(), "an unlocked leftover survives");
    }

    #[test]
    fn reseal_makes_edited_bytes_pass_both_checksums() {
        let mut bytes = sample(6);
        let last = bytes.len() - 1;
        bytes[last] ^= 1;
        bytes[HEADER_SIZE + 20] ^= 1;
        assert!(open_bytes(&bytes, &OpenOptions::default()).is_err());
        reseal(&mut bytes);
        bytes[HEADER_SIZE + 20] ^= 1;
        reseal(&mut bytes);
        assert!(open_bytes(&bytes, &OpenOptions::default()).is_ok());
    }
}
