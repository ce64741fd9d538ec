//! The seed corpus and a few hundred seeded mutations of it, through every reader, in
//! seconds: no panic and no slow input (the long runs are `bench/fuzz.sh`).

use std::path::PathBuf;
use std::time::Duration;
use touchtrack_fuzz::{fuzz, Reader};

#[test]
fn every_reader_survives_the_corpus_and_its_mutations() {
    let corpus = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("corpus");
    let crashes = tempfile::tempdir().unwrap();
    std::panic::set_hook(Box::new(|_| {}));
    let mut found = Vec::new();
    for reader in Reader::ALL {
        let s = fuzz(
            reader,
            &corpus,
            crashes.path(),
            7,
            Duration::from_secs(60),
            400,
        )
        .unwrap();
        assert_eq!(s.executions, 400, "{reader:?}");
        if s.crashes + s.hangs > 0 {
            found.push((reader, s));
        }
    }
    let _ = std::panic::take_hook();
    assert!(found.is_empty(), "{found:?}");
}
