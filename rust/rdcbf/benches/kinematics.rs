//! Kinematics timings on the UR5e model: forward kinematics with all capsule endpoints, one
//! point Jacobian, and what a filter step needs (FK plus the Jacobians of both endpoints of
//! every capsule).

use std::hint::black_box;

use criterion::{criterion_group, criterion_main, Criterion};
use rdcbf::kinematics::{ur5e_on_holonomic_base, FkState};
use rdcbf::math::{Jacobian, VectorN};

fn kinematics(c: &mut Criterion) {
    let model = ur5e_on_holonomic_base();
    let mut state = FkState::new(&model);
    let q = VectorN::from_column_slice(&[0.3, -0.2, 0.4, -1.1, 1.3, -0.7, 1.2, 0.5]);
    c.bench_function("forward_with_capsules", |b| {
        b.iter(|| {
            model.forward(black_box(&q), &mut state).unwrap();
            black_box(state.capsule_segments()[0]);
        })
    });

    model.forward(&q, &mut state).unwrap();
    let gripper = model.capsule_index("gripper").unwrap();
    let body = model.capsules()[gripper].body;
    let (_, tip) = model.capsule_endpoints(&state, gripper).unwrap();
    let mut jac = Jacobian::zeros();
    c.bench_function("point_jacobian_gripper_tip", |b| {
        b.iter(|| {
            model
                .point_jacobian(black_box(&state), body, black_box(&tip), &mut jac)
                .unwrap();
            black_box(&jac);
        })
    });

    let mut jacobians = vec![Jacobian::zeros(); 2 * model.n_capsules()];
    c.bench_function("forward_and_all_endpoint_jacobians", |b| {
        b.iter(|| {
            model.forward(black_box(&q), &mut state).unwrap();
            for (c, capsule) in model.capsules().iter().enumerate() {
                let [p0, p1] = state.capsule_segments()[c];
                let (j0, j1) = jacobians.split_at_mut(2 * c + 1);
                model
                    .point_jacobian(&state, capsule.body, &p0, &mut j0[2 * c])
                    .unwrap();
                model
                    .point_jacobian(&state, capsule.body, &p1, &mut j1[0])
                    .unwrap();
            }
            black_box(&jacobians);
        })
    });
}

criterion_group!(benches, kinematics);
criterion_main!(benches);
