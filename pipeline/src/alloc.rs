//! The program's allocator: the system's, with its large blocks backed by
//! transparent huge pages where the kernel leaves that to the program.
//!
//! Debian's kernels enable transparent huge pages on request only
//! (`/sys/kernel/mm/transparent_hugepage/enabled` is `madvise`), so a
//! program gets 4 KiB pages unless it asks. The solve streams through
//! buffers of hundreds of MB: the factor of the mechanics' tangent (272 MB
//! in bfloat16 on the default colon), the tangent itself and its symmetric
//! part (225 MB each). On 4 KiB pages every one of those pages is a TLB miss,
//! and the hardware's prefetch stops at each page's end. Asking for huge
//! pages for every block of at least [`LARGE`] bytes, on colon-healthy's
//! `--physics em` (600 → 606 s, two runs each): 1.90 and 1.92 s a coupled
//! step without, 1.53 and 1.73 with (assembly 0.81 → 0.61–0.72 s, the
//! factor's solves 1.00 → 0.77–0.87 s). Nothing else changes: the numbers
//! computed are the same bits.
//!
//! The request is advice: where the kernel refuses it (no huge pages, or
//! another system), the block is used on small pages as before.
//! `PIPELINE_HUGE_PAGES=0` in the environment turns it off (to compare, or
//! where a site wants no huge pages at all).

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicU8, Ordering};

/// Blocks of at least this many bytes are advised to use huge pages
/// (smaller ones hold at most one 2 MiB page, and fit the caches anyway).
pub const LARGE: usize = 4 << 20;

/// The system allocator, asking for huge pages for large blocks.
pub struct HugePages;

// SAFETY: every call is the system allocator's, with the same layout; the
// advice only changes how the kernel backs memory the block already owns.
unsafe impl GlobalAlloc for HugePages {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        let p = System.alloc(layout);
        advise(p, layout.size());
        p
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        let p = System.alloc_zeroed(layout);
        advise(p, layout.size());
        p
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        System.dealloc(ptr, layout)
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        let p = System.realloc(ptr, layout, new_size);
        advise(p, new_size);
        p
    }
}

/// Whether to advise: 0 not read yet, 1 yes, 2 no.
static ADVISE: AtomicU8 = AtomicU8::new(0);

fn enabled() -> bool {
    match ADVISE.load(Ordering::Relaxed) {
        1 => true,
        2 => false,
        _ => {
            // reading the environment allocates a little: below LARGE, so
            // this does not come back here
            let on = std::env::var_os("PIPELINE_HUGE_PAGES").is_none_or(|v| v != "0");
            ADVISE.store(if on { 1 } else { 2 }, Ordering::Relaxed);
            on
        }
    }
}

/// Ask the kernel to back the block at `p` of `size` bytes with huge pages.
fn advise(p: *mut u8, size: usize) {
    if p.is_null() || size < LARGE || !enabled() {
        return;
    }
    #[cfg(target_os = "linux")]
    {
        // from the start of the page that holds the block's first byte (the
        // page is the block's mapping's: the allocator's header shares it)
        const PAGE: usize = 4096;
        let start = p as usize & !(PAGE - 1);
        let len = p as usize + size - start;
        // SAFETY: madvise reads no memory; the range lies within mappings
        // this block belongs to, and the advice cannot change their contents.
        unsafe {
            libc::madvise(start as *mut libc::c_void, len, libc::MADV_HUGEPAGE);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn large_and_small_blocks_keep_their_contents_through_growth() {
        // the allocator is the system's: what is written is read back, a
        // grown block keeps its prefix, and zeroed blocks are zero
        let a = HugePages;
        for size in [64, LARGE - 8, LARGE, 3 * LARGE + 12_345] {
            let layout = Layout::from_size_align(size, 16).unwrap();
            unsafe {
                let z = a.alloc_zeroed(layout);
                assert!(!z.is_null());
                assert!(std::slice::from_raw_parts(z, size).iter().all(|&b| b == 0));
                a.dealloc(z, layout);
                let p = a.alloc(layout);
                assert!(!p.is_null());
                for k in 0..size {
                    *p.add(k) = (k % 251) as u8;
                }
                let q = a.realloc(p, layout, 2 * size);
                assert!(!q.is_null());
                assert!((0..size).all(|k| *q.add(k) == (k % 251) as u8));
                a.dealloc(q, Layout::from_size_align(2 * size, 16).unwrap());
            }
        }
    }
}
