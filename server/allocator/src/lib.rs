//! The server's allocator: jemalloc, except that a zeroed allocation is zeroed by writing zeros.
//!
//! jemalloc zeroes a large zeroed allocation (`vec![0.0; n]`, of which burn's tensors are made)
//! by handing its pages back to the system (`MADV_DONTNEED`) and letting them fault in again as
//! fresh zero pages, unless it runs on transparent huge pages (`thp:always`), where it writes
//! zeros so as not to split a huge page. The engine makes such tensors all the time: without huge
//! pages a stateless tick of a real scene took 4,456 minor page faults and 1.46x the CPU. With
//! huge pages it took 17, but after a thousand sessions came and went the huge pages kept some 50
//! MiB of RSS above a fresh server's, holding the allocator's metadata scattered over them. Writing
//! zeros over pages that are still resident costs what huge pages did, without them
//! (docs/results.md, Sessions, Memory).
//!
//! The workspace's one crate that allows `unsafe_code`; every unsafe block says why it is sound.
#![allow(unsafe_code)]
#![deny(unsafe_op_in_unsafe_fn, clippy::undocumented_unsafe_blocks)]

use std::alloc::{GlobalAlloc, Layout};

use tikv_jemallocator::Jemalloc;

/// jemalloc, with [`GlobalAlloc::alloc_zeroed`] an allocation followed by a write of zeros.
#[derive(Clone, Copy, Debug, Default)]
pub struct Allocator;

// SAFETY: every method forwards to jemalloc's, which keeps `GlobalAlloc`'s contract, with the
// caller's arguments unchanged; `alloc_zeroed` returns what `alloc` returned for the same layout,
// with all `layout.size()` bytes of it set to zero, as that contract asks.
unsafe impl GlobalAlloc for Allocator {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        // SAFETY: the caller keeps `alloc`'s contract, which is jemalloc's.
        unsafe { Jemalloc.alloc(layout) }
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        // SAFETY: as for `alloc`.
        let ptr = unsafe { Jemalloc.alloc(layout) };
        if !ptr.is_null() {
            // SAFETY: a non-null result of `alloc` is valid for writes of `layout.size()` bytes.
            unsafe { ptr.write_bytes(0, layout.size()) };
        }
        ptr
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: `ptr` came from this allocator with `layout` (the caller's contract), so from
        // jemalloc with it.
        unsafe { Jemalloc.dealloc(ptr, layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        // SAFETY: as for `dealloc`, and `new_size` is valid for `layout`'s alignment (the
        // caller's contract).
        unsafe { Jemalloc.realloc(ptr, layout, new_size) }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Large enough for jemalloc to serve it from its own pages (a large extent).
    const SIZE: usize = 4 << 20;

    #[test]
    fn a_zeroed_allocation_is_zero_where_a_freed_one_was_written() {
        let layout = Layout::from_size_align(SIZE, 64).unwrap_or_else(|e| unreachable!("{e}"));
        for _ in 0..4 {
            // SAFETY: the layout is not zero-sized; each buffer is written within its size and
            // freed with its layout.
            unsafe {
                let dirty = Allocator.alloc(layout);
                assert!(!dirty.is_null());
                dirty.write_bytes(0xA5, SIZE);
                Allocator.dealloc(dirty, layout);
                let zeroed = Allocator.alloc_zeroed(layout);
                assert!(!zeroed.is_null());
                let bytes = std::slice::from_raw_parts(zeroed, SIZE);
                assert!(
                    bytes.iter().all(|&b| b == 0),
                    "a zeroed allocation held old bytes"
                );
                Allocator.dealloc(zeroed, layout);
            }
        }
    }

    #[test]
    fn a_reallocation_keeps_the_bytes() {
        let layout = Layout::from_size_align(64, 8).unwrap_or_else(|e| unreachable!("{e}"));
        // SAFETY: as above; the grown buffer is freed with its new size.
        unsafe {
            let small = Allocator.alloc_zeroed(layout);
            assert!(!small.is_null());
            small.write_bytes(7, 64);
            let grown = Allocator.realloc(small, layout, SIZE);
            assert!(!grown.is_null());
            assert!(
                std::slice::from_raw_parts(grown, 64)
                    .iter()
                    .all(|&b| b == 7)
            );
            let grown_layout =
                Layout::from_size_align(SIZE, 8).unwrap_or_else(|e| unreachable!("{e}"));
            Allocator.dealloc(grown, grown_layout);
        }
    }
}
