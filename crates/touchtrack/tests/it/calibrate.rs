//! `calibrate`: a simulated session recorded by a miscalibrated rig (motion capture 5 mm and 1°
//! off the robot's frame, the robot's clock 15 ms late, the marker 4 mm off the object's
//! origin) gives those offsets back from its contacts, and tracking with them is as good as
//! with a calibrated rig.

use crate::common;

use common::{bin, temp_dir};

#[test]
fn a_known_rig_error_is_recovered_and_tracking_with_it_is_as_with_the_truth() {
    let d = temp_dir("calibrate", "session");
    let sim = |out: &str, extra: &[&str]| {
        let o = bin()
            .args(["simulate-push", "--pushes", "6", "--seed", "4100", "--out"])
            .arg(d.join(out))
            .args(extra)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    };
    sim("err", &["--rig-error", "0.005,0,1,0.015,0.004,-0.002"]);
    sim("true", &[]);
    let o = bin()
        .arg("calibrate")
        .arg(d.join("err/push-log"))
        .args(["--json", "--out"])
        .arg(d.join("calib.json"))
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let f = |k: usize| v["frame"][k].as_f64().unwrap();
    assert!((f(0) - 0.005).abs() < 0.5e-3 && f(1).abs() < 0.5e-3, "{v}");
    assert!((f(2).to_degrees() - 1.0).abs() < 0.1, "{v}");
    assert!(
        (v["time_offset_s"].as_f64().unwrap() - 0.015).abs() < 2e-3,
        "{v}"
    );
    let (_, m) = v["markers"].as_object().unwrap().iter().next().unwrap();
    let m = [m[0].as_f64().unwrap(), m[1].as_f64().unwrap()];
    assert!(
        (m[0] - 0.004).abs() < 0.5e-3 && (m[1] + 0.002).abs() < 0.5e-3,
        "{v}"
    );
    let after = v["residual_mm"]["after"].as_f64().unwrap();
    assert!(
        after < 0.2 * v["residual_mm"]["before"].as_f64().unwrap(),
        "{v}"
    );
    let smoothed = |input: &str, extra: &[&str], out: &str| {
        let o = bin()
            .arg("track-log")
            .arg(d.join(input))
            .args(extra)
            .args(["--json", "--out"])
            .arg(d.join(out))
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        v["summary"]
            .as_array()
            .unwrap()
            .iter()
            .find(|m| m["method"] == "smoothed")
            .unwrap()["median_trans_rmse_mm"]
            .as_f64()
            .unwrap()
    };
    let calib = d.join("calib.json");
    let with_error = smoothed("err/push-log", &[], "a");
    let calibrated = smoothed("err/push-log", &["--calib", calib.to_str().unwrap()], "b");
    let truth = smoothed("true/push-log", &[], "c");
    assert!(calibrated < with_error, "{calibrated} vs {with_error}");
    assert!(
        (calibrated - truth).abs() < 0.1 * truth,
        "{calibrated} vs {truth}"
    );
    // `fit --logs --calib` fits on the calibrated logs (the default θ's validation loss is
    // the calibrated tracker's) and records the calibration; the overlap refusal still knows
    // the logs as recorded, and tracking them without --calib is warned about.
    let fit = |extra: &[&str], out: &str| {
        let o = bin()
            .args(["fit", "--max-rounds", "1", "--json", "--logs"])
            .arg(d.join("err/push-log"))
            .args(extra)
            .arg("--out")
            .arg(d.join(out))
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        serde_json::from_slice::<serde_json::Value>(&o.stdout).unwrap()
    };
    let raw = fit(&[], "theta_raw.json");
    let cal = fit(&["--calib", calib.to_str().unwrap()], "theta_cal.json");
    let loss = |v: &serde_json::Value| v["default_validation_loss"].as_f64().unwrap();
    assert!(loss(&cal) < loss(&raw), "{} vs {}", loss(&cal), loss(&raw));
    assert_eq!(cal["data"]["calibration"], calib.to_str().unwrap());
    assert!(raw["data"].get("calibration").is_none(), "{raw}");
    let o = bin()
        .arg("track-log")
        .arg(d.join("err/push-log/push_0005.json"))
        .arg("--params")
        .arg(d.join("theta_cal.json"))
        .arg("--out")
        .arg(d.join("refused"))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && err.contains("was fitted or validated on this log"),
        "{err}"
    );
    assert!(err.contains("tracked without --calib"), "{err}");
    // One push does not pin the frame, the clock and the marker down: refused by name.
    let o = bin()
        .arg("calibrate")
        .arg(d.join("err/push-log/push_0000.json"))
        .arg("--out")
        .arg(d.join("one.json"))
        .output()
        .unwrap();
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("do not constrain") || err.contains("contact samples"),
        "{err}"
    );
    assert!(!d.join("one.json").exists());
    std::fs::remove_dir_all(&d).ok();
}
