//! Every registered sensor model through the one generic suite
//! (`roamfree_core::testing::sensors::check_sensor_model`): spec consistency, its error's size
//! and finiteness, kinematic ⇔ twist, and Jacobians against finite differences in every layout.
//! The registry is the list that drives the Python enum and the docs too, so a model that is
//! registered is tested, and one that is not is nowhere.

use std::collections::BTreeSet;

use roamfree_core::sensors::registry;
use roamfree_core::testing::sensors::check_sensor_model;

#[test]
fn every_registered_model_passes_the_generic_suite() {
    for (k, kind) in registry::builtin().iter().enumerate() {
        check_sensor_model(kind.as_ref(), 1000 + k as u64, 12).unwrap();
    }
}

#[test]
fn every_registered_model_documents_its_reading_and_equation() {
    for kind in registry::builtin() {
        let spec = kind.spec();
        for (what, text) in [("summary", &spec.summary), ("reading", &spec.reading), ("equation", &spec.equation)] {
            assert!(!text.trim().is_empty(), "{}: no {what} (the docs' sensor table shows it)", spec.name);
        }
        for p in spec.parameters.iter() {
            assert!(!p.doc.trim().is_empty(), "{}: parameter '{}' has no doc", spec.name, p.suffix);
        }
    }
}

#[test]
fn registered_names_are_unique_and_found_by_name_in_any_case() {
    let names: Vec<String> = registry::builtin().iter().map(|k| k.spec().name.to_string()).collect();
    let unique: BTreeSet<&String> = names.iter().collect();
    assert_eq!(unique.len(), names.len(), "{names:?}");
    for name in &names {
        assert_eq!(registry::find(&name.to_lowercase()).unwrap().spec().name, name.as_str());
    }
    assert!(registry::find("SONAR").is_none());
}
