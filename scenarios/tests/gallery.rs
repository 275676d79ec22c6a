//! Episode GIFs: the overlay says which decision is running and how each ended, the last
//! frames the verdict; the gallery page escapes what it shows.

mod common;
use common::*;

use astra_physics::Camera;
use astra_scenarios::expert::{Expert, ExpertOptions};
use astra_scenarios::gallery::{
    Entry, FRAME_EVERY_STEPS, HOLD_FRAMES, Recording, annotate, gif_name, index_html, record_task,
};

/// How many pixels of the top band (`rows` rows) have exactly `color`.
fn count(frame: &astra_physics::Frame, rows: std::ops::Range<usize>, color: [u8; 3]) -> usize {
    let w = frame.width as usize;
    rows.flat_map(|y| (0..w).map(move |x| (x, y)))
        .filter(|&(x, y)| {
            let i = 3 * (y * w + x);
            frame.rgb[i..i + 3] == color
        })
        .count()
}

#[test]
fn an_expert_episode_is_recorded_and_annotated() {
    let suite = suite();
    let split = suite.split("seen_0").unwrap();
    let task = suite.task("white_ball_into_blue_bin").unwrap();
    let mut expert = Expert::new(suite.catalogue.clone(), ExpertOptions::default());
    let camera = Camera::tabletop(160, 120);
    let (record, mut recording): (_, Recording) = record_task(
        &astra_robots::panda(),
        &suite,
        split,
        task,
        3,
        &mut expert,
        &camera,
    )
    .unwrap();
    assert!(record.success, "{:?}", record.failure);
    // One frame every 100 steps of the episode's simulated time.
    let expected = (record.sim_time_s * 1000.0 / FRAME_EVERY_STEPS as f64).floor() as usize;
    assert!(
        recording.frames.len().abs_diff(expected) <= 1,
        "{} frames for {} s",
        recording.frames.len(),
        record.sim_time_s
    );
    assert_eq!(recording.frames.len(), recording.times.len());
    let plain = recording.frames.clone();
    let n = plain.len();
    annotate(&mut recording, &record, suite.max_decision_steps);
    assert_eq!(recording.frames.len(), n + HOLD_FRAMES);
    let band = 0..6;
    for (i, f) in recording.frames.iter().enumerate() {
        // White text on the band on every frame; the green verdict only on the held ones.
        assert!(count(f, band.clone(), [240, 240, 240]) > 20, "frame {i}");
        let green = count(f, 26..40, [90, 220, 90]);
        assert_eq!(green > 0, i >= n, "frame {i}: {green} verdict pixels");
        assert_eq!(
            count(f, 26..40, [240, 90, 80]),
            0,
            "a failure verdict on a success"
        );
    }
    // Below the band the picture is the camera's.
    let below = 3 * 160 * 40;
    assert_eq!(
        recording.frames[n / 2].rgb[below..],
        plain[n / 2].rgb[below..]
    );
    // Two different decisions draw different first lines.
    let first_decision = recording
        .times
        .iter()
        .position(|&t| t >= record.steps[1].observation.time);
    let last_decision = recording
        .times
        .iter()
        .position(|&t| t >= record.steps[record.steps.len() - 1].observation.time);
    let (a, b) = (first_decision.unwrap(), last_decision.unwrap());
    assert_ne!(
        recording.frames[a].rgb[..3 * 160 * 12],
        recording.frames[b].rgb[..3 * 160 * 12]
    );
}

#[test]
fn names_and_the_page_are_safe() {
    assert_eq!(gif_name("seen 0", "a/b<c>", 7), "seen_0-a_b_c_-7.gif");
    let e = Entry {
        file: "x.gif".into(),
        split: "seen_0".into(),
        task: "red_<cube>".into(),
        seed: 3,
        prompt: "put \"it\" & go".into(),
        verdict: "FAILURE: wrong_object".into(),
        failure: Some("no success after 20 decisions".into()),
        command: "astra run s.toml --seed 3".into(),
        mismatch: Some("evaluated: a; replayed: b".into()),
    };
    let html = index_html("2 < 3", &[e]);
    assert!(html.contains("<title>2 &lt; 3</title>"));
    assert!(html.contains("red_&lt;cube&gt;") && !html.contains("red_<cube>"));
    assert!(html.contains("put &quot;it&quot; &amp; go"));
    assert!(html.contains("<img src=\"x.gif\""));
    assert!(html.contains("replay differs: evaluated: a; replayed: b"));
    assert_eq!(html.matches("<figure>").count(), 1);
}
