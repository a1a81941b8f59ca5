//! The reader's heap stays bounded by what a compressed chunk states, not by
//! what its payload decompresses to: a counting allocator measures the peak
//! while a decompression bomb (1 MiB stated, 256 MiB of zeros inside) is
//! read. Its own test binary, one test, so no other thread allocates meanwhile.

#[path = "common/mcap_chunks.rs"]
mod mcap_chunks;

use std::alloc::{GlobalAlloc, Layout, System};
use std::io::Cursor;
use std::sync::atomic::{AtomicUsize, Ordering};

use mcap_chunks::{Chunk, Compression};
use spanwatch::record::{Damage, Item, Reader, ReaderOptions};

struct Counting;

static CURRENT: AtomicUsize = AtomicUsize::new(0);
static PEAK: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        let p = unsafe { System.alloc(layout) };
        if !p.is_null() {
            let now = CURRENT.fetch_add(layout.size(), Ordering::Relaxed) + layout.size();
            PEAK.fetch_max(now, Ordering::Relaxed);
        }
        p
    }

    unsafe fn dealloc(&self, p: *mut u8, layout: Layout) {
        unsafe { System.dealloc(p, layout) };
        CURRENT.fetch_sub(layout.size(), Ordering::Relaxed);
    }
}

#[global_allocator]
static ALLOC: Counting = Counting;

const MAGIC: [u8; 8] = [0x89, b'M', b'C', b'A', b'P', 0x30, b'\r', b'\n'];

#[test]
fn a_decompression_bomb_costs_its_stated_size_not_its_content() {
    let stated: u64 = 1 << 20;
    let content = vec![0u8; 256 << 20];
    for c in [Compression::Zstd, Compression::Lz4] {
        let payload = c.compress(&content);
        let mut file = MAGIC.to_vec();
        // Header: empty profile and library.
        file.push(0x01);
        file.extend_from_slice(&8u64.to_le_bytes());
        file.extend_from_slice(&[0u8; 8]);
        let chunk_at = file.len() as u64;
        file.extend(
            Chunk {
                start_time: 0,
                end_time: 0,
                uncompressed_size: stated,
                crc: 0,
                compression: c.name(),
                payload: &payload,
            }
            .record(),
        );
        let base = CURRENT.load(Ordering::Relaxed);
        PEAK.store(base, Ordering::Relaxed);
        let items: Vec<Item> =
            Reader::stream(Cursor::new(&file[..]), ReaderOptions::default()).collect();
        let peak = PEAK.load(Ordering::Relaxed) - base;
        assert_eq!(
            items,
            vec![Item::Damage {
                byte_offset: chunk_at,
                reason: Damage::ChunkLong {
                    compression: c.name(),
                    stated
                }
            }]
        );
        // The stated size, the record read whole, the decoder's own buffers
        // (lz4: two 4 MiB blocks at most; zstd: none on this heap, see
        // below). Unbounded, it would be 256 MiB.
        let bound = stated as usize + 2 * file.len() + (10 << 20);
        eprintln!("{c:?}: payload {} B, peak heap {peak} B", payload.len());
        assert!(peak < bound, "{c:?}: peak {peak} B over {bound} B");
        if c == Compression::Zstd {
            // libzstd allocates its context with C's malloc, outside this
            // count: decoding the bomb one-shot into the stated size, as the
            // reader does, leaves it small (it keeps no window: the output is
            // the history).
            let mut dctx = zstd_safe::DCtx::create();
            let mut out = vec![0u8; stated as usize];
            assert!(dctx.decompress(&mut out[..], &payload).is_err());
            let size = dctx.sizeof();
            eprintln!("libzstd context after the bomb: {size} B");
            assert!(size < 1 << 20, "libzstd context {size} B");
        }
    }
}
