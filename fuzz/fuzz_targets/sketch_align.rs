//! Fuzz target `sketch_align`: [`deformd::fuzzing::sketch_align`] must not panic or hang
//! on any input (its properties are asserted inside).
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let _ = deformd::fuzzing::sketch_align(data);
});
