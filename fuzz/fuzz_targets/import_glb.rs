//! Fuzz target `import_glb`: [`deformd::fuzzing::import_glb`] must not panic or hang
//! on any input (its properties are asserted inside).
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let _ = deformd::fuzzing::import_glb(data);
});
