//! Shared by the integration tests and benches that include it (`mod common;` or
//! `#[path = "../common/mod.rs"] mod common;`): a seeded RNG and a per-thread counting
//! allocator for the zero-allocation tests.
#![allow(dead_code)]

use rdcbf::math::{Real, VectorN};

/// xorshift64* (Vigna), enough for reproducible test data.
#[derive(Debug, Clone)]
pub struct Rng(u64);

impl Rng {
    pub fn new(seed: u64) -> Self {
        Self(seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1)
    }
    pub fn next_u64(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }
    /// Uniform in `[0, 1)`.
    pub fn unit(&mut self) -> Real {
        (self.next_u64() >> 11) as Real / (1u64 << 53) as Real
    }
    pub fn uniform(&mut self, a: Real, b: Real) -> Real {
        a + (b - a) * self.unit()
    }
    /// Uniform in `0..n` (`n > 0`).
    pub fn index(&mut self, n: usize) -> usize {
        (self.next_u64() % n as u64) as usize
    }
    pub fn chance(&mut self, p: Real) -> bool {
        self.unit() < p
    }
    pub fn normal(&mut self) -> Real {
        let u1 = self.unit().max(1e-300);
        let u2 = self.unit();
        (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
    }
    pub fn gaussian(&mut self) -> VectorN {
        VectorN::from_fn(|_, _| self.normal())
    }
    pub fn direction(&mut self) -> VectorN {
        loop {
            let v = self.gaussian();
            let n = v.norm();
            if n > 1e-3 {
                return v / n;
            }
        }
    }
    pub fn in_box(&mut self, lo: &VectorN, hi: &VectorN) -> VectorN {
        VectorN::from_fn(|i, _| self.uniform(lo[i], hi[i]))
    }
}

/// Declares a per-thread counting `#[global_allocator]` and `fn allocations() -> usize` in the
/// calling test crate (per thread, so the harness's other threads do not count).
#[macro_export]
macro_rules! counting_allocator {
    () => {
        struct Counting;

        thread_local! {
            static ALLOCATIONS: std::cell::Cell<usize> = const { std::cell::Cell::new(0) };
        }

        unsafe impl std::alloc::GlobalAlloc for Counting {
            unsafe fn alloc(&self, layout: std::alloc::Layout) -> *mut u8 {
                ALLOCATIONS.with(|c| c.set(c.get() + 1));
                unsafe { std::alloc::System.alloc(layout) }
            }
            unsafe fn dealloc(&self, ptr: *mut u8, layout: std::alloc::Layout) {
                unsafe { std::alloc::System.dealloc(ptr, layout) }
            }
            unsafe fn realloc(
                &self,
                ptr: *mut u8,
                layout: std::alloc::Layout,
                new_size: usize,
            ) -> *mut u8 {
                ALLOCATIONS.with(|c| c.set(c.get() + 1));
                unsafe { std::alloc::System.realloc(ptr, layout, new_size) }
            }
        }

        #[global_allocator]
        static GLOBAL: Counting = Counting;

        fn allocations() -> usize {
            ALLOCATIONS.with(|c| c.get())
        }
    };
}
