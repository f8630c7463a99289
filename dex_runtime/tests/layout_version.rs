//! A process must refuse a service that a binary of another layout version
//! created, and say which versions; services of one prefix are invisible to
//! another; a clean shutdown leaves no files of the prefix behind.

use dex_runtime::ipc::{Ipc, IpcError, LAYOUT_ATTRIBUTE, config_for, prefix_files, retire_prefix};
use iceoryx2::prelude::*;
use iceoryx2::service::attribute::{AttributeKey, AttributeSpecifier, AttributeValue};
use shm_layout::LAYOUT_VERSION;
use shm_layout::hand::HandState;
use shm_layout::health::Health;
use shm_layout::services;

fn prefix(tag: &str) -> String {
    format!("tlv{tag}{}", std::process::id())
}

#[test]
fn service_from_another_layout_version_is_refused_naming_both_versions() {
    let p = prefix("old");
    // An "old binary": creates hand/state with layout version 0 and the same type.
    let config = config_for(&p).unwrap();
    let old_node = NodeBuilder::new()
        .config(&config)
        .create::<ipc::Service>()
        .unwrap();
    let name = ServiceName::new(services::HAND_STATE.name).unwrap();
    let spec = AttributeSpecifier::new()
        .define(
            &AttributeKey::new(LAYOUT_ATTRIBUTE.as_bytes()).unwrap(),
            &AttributeValue::new(b"0").unwrap(),
        )
        .unwrap();
    let _old = old_node
        .service_builder(&name)
        .publish_subscribe::<HandState>()
        .create_with_attributes(&spec)
        .unwrap();

    let ipc = Ipc::open("newer", &p).unwrap();
    let err = ipc
        .subscriber::<HandState>(&services::HAND_STATE)
        .unwrap_err();
    match &err {
        IpcError::LayoutMismatch {
            service,
            found,
            ours,
            ..
        } => {
            assert_eq!(service, "hand/state");
            assert_eq!(found, "0");
            assert_eq!(*ours, LAYOUT_VERSION);
        }
        other => panic!("expected a layout mismatch, got {other}"),
    }
    let text = err.to_string();
    assert!(text.contains("version 0"), "{text}");
    assert!(
        text.contains(&format!("version {LAYOUT_VERSION}")),
        "{text}"
    );
    drop(ipc);
    drop(_old);
    drop(old_node);
    assert!(retire_prefix(&p).unwrap().is_empty());
}

#[test]
fn same_version_connects_and_prefixes_are_isolated() {
    let a = prefix("a");
    let b = prefix("b");
    {
        let ia = Ipc::open("pub_a", &a).unwrap();
        let ib = Ipc::open("sub_b", &b).unwrap();
        let pubr = ia.publisher::<Health>(&services::SYSTEM_HEALTH).unwrap();
        let sub_a = ia.subscriber::<Health>(&services::SYSTEM_HEALTH).unwrap();
        let sub_b = ib.subscriber::<Health>(&services::SYSTEM_HEALTH).unwrap();
        let mut hb = dex_runtime::process::Heartbeat::new(&ia, "tester").unwrap();
        assert!(hb.beat_if_due(true).unwrap());
        drop(pubr);
        let got = sub_a
            .receive()
            .unwrap()
            .expect("heartbeat on the same prefix");
        assert_eq!(got.process.as_str(), "tester");
        assert_eq!(got.layout_version, LAYOUT_VERSION);
        assert!(
            sub_b.receive().unwrap().is_none(),
            "another prefix must not see it"
        );
        assert!(
            !prefix_files(&a).is_empty(),
            "a live system has files of its prefix"
        );
    }
    // Nodes clean up their own resources when dropped; retiring the prefix
    // removes iceoryx2's per-prefix management segment too.
    assert!(
        retire_prefix(&a).unwrap().is_empty(),
        "left behind: {:?}",
        prefix_files(&a)
    );
    assert!(
        retire_prefix(&b).unwrap().is_empty(),
        "left behind: {:?}",
        prefix_files(&b)
    );
}

#[test]
fn bad_prefix_is_refused_with_the_rule() {
    let err = Ipc::open("x", "has space").unwrap_err();
    assert!(
        err.to_string()
            .contains("invalid system prefix \"has space\""),
        "{err}"
    );
}
