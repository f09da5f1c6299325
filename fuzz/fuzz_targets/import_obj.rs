//! Fuzz target `import_obj`: [`deformd::fuzzing::import_obj`] must not panic or hang
//! on any input (its properties are asserted inside).
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let _ = deformd::fuzzing::import_obj(data);
});
