// The machine's planar chain in the X-Z plane, from the model JSON of a run request:
// the same kinematics as src/assembly/kinematics.rs (docs/model.md §1-§2), so that the
// page draws the machine the model computes. No DOM here (tests/e2e/lib.test.mjs imports
// it; the browser test compares it with the `static` event's `geometry`).
//
// q = [θ0, θ1, θ2, θ3, θ4, θ5] deviations from the rest pose (SI); θ2 (slew) does not move
// anything in the plane. x1 (optional) shifts the undercarriage horizontally.

const MEMBERS = { L1: 0, L2: 1, L3: 2, L4: 3, L5: 4 };
const CYLINDERS = ["boom", "stick", "bucket"];
const DEG = Math.PI / 180;

const rot = (phi, [x, z]) => [x * Math.cos(phi) - z * Math.sin(phi), x * Math.sin(phi) + z * Math.cos(phi)];
const add = (a, b) => [a[0] + b[0], a[1] + b[1]];
const sub = (a, b) => [a[0] - b[0], a[1] - b[1]];
const scale = (a, k) => [a[0] * k, a[1] * k];
const norm = (a) => Math.hypot(a[0], a[1]);

const pinOf = (p) => ({ member: MEMBERS[p?.member] ?? -1, at: p?.at_m ?? [0, 0] });

/** The chain of an excavator model (`request.model`), or null when it is not one. */
export function chainOf(model) {
  if (!model || model.kind !== "excavator" || !Array.isArray(model.members) || model.members.length !== 5) return null;
  const m = model.members;
  const s = m.map((x) => x.s_m);
  const t = m.map((x) => x.t_m);
  const mass = m.map((x) => x.mass_kg);
  const points = [];
  const payload = model.payload;
  if (payload?.point_mass) points.push({ mass: payload.point_mass.mass_kg, at: { member: 4, local: payload.point_mass.at_m } });
  if (payload?.loaded_bucket) {
    mass[4] = payload.loaded_bucket.mass_kg;
    t[4] = payload.loaded_bucket.t_m;
  }
  const cylinders = CYLINDERS.map((name, i) => {
    const c = model.cylinders?.[name];
    const att = c?.attachment ?? {};
    const half = 0.5 * (c?.mass_kg ?? 0) * (c?.count ?? 1);
    let geom = null;
    if (att.pins) geom = { kind: "pins", base: pinOf(att.pins.base), rod: pinOf(att.pins.rod) };
    else if (att.four_bar) {
      const f = att.four_bar;
      geom = {
        kind: "four_bar",
        base: pinOf(f.base),
        g: pinOf(f.guide_pivot),
        gj: f.guide_link_m,
        jk: f.connecting_link_m,
        k: pinOf(f.bucket_pin),
        left: f.j_side === "left",
      };
    } else geom = { kind: "arm", joint: i + 2 };
    if (half > 0) {
      if (geom.kind === "pins") {
        points.push({ mass: half, at: { member: geom.base.member, local: geom.base.at } });
        points.push({ mass: half, at: { member: geom.rod.member, local: geom.rod.at } });
      } else if (geom.kind === "four_bar") {
        points.push({ mass: half, at: { member: geom.base.member, local: geom.base.at } });
        points.push({ mass: half, at: { linkJ: i } });
      } else {
        points.push({ mass: 2 * half, at: { joint: i + 2 } });
      }
    }
    return { name, ...geom };
  });
  const pose = model.pose_deg ?? {};
  const sup = model.support ?? {};
  const gauge = sup.gauge_m ?? 2;
  return {
    s,
    t,
    mass,
    points,
    cylinders,
    pose: [(pose.theta3 ?? 0) * DEG, (pose.theta4 ?? 0) * DEG, (pose.theta5 ?? 0) * DEG],
    halfGauge: gauge / 2,
    shoeWidth: sup.shoe_width_m ?? 0.5,
    centreHeight: sup.centre_height_m ?? 0.5,
    tippingLineX: sup.tipping_line_x_m ?? gauge / 2 + (sup.shoe_width_m ?? 0.5) / 2,
  };
}

/** Joints O1 … O5, the tooth tip and the absolute angles φ1 … φ5 at q (eq. 4). */
export function frames(chain, q, x1 = 0) {
  const [o3, o4, o5] = chain.pose;
  const phi1 = q[1] ?? 0;
  const phi3 = phi1 + (q[3] ?? 0) + o3;
  const phi4 = phi3 + (q[4] ?? 0) + o4;
  const phi5 = phi4 + (q[5] ?? 0) + o5;
  const phi = [phi1, phi1, phi3, phi4, phi5];
  const origin = [[x1, q[0] ?? 0]];
  for (let i = 1; i < 5; i++) origin.push(add(origin[i - 1], rot(phi[i - 1], chain.s[i - 1])));
  const tip = add(origin[4], rot(phi[4], chain.s[4]));
  return { origin, phi, tip };
}

const point = (f, member, local) => add(f.origin[member], rot(f.phi[member], local));

/** The four-bar joint J, or null when the linkage cannot close. */
function linkJ(c, f) {
  const pg = point(f, c.g.member, c.g.at);
  const d = sub(point(f, c.k.member, c.k.at), pg);
  const dist = norm(d);
  if (!(dist <= c.gj + c.jk && dist >= Math.abs(c.gj - c.jk) && dist > 0)) return null;
  const a = (dist * dist + c.gj * c.gj - c.jk * c.jk) / (2 * dist);
  const h2 = c.gj * c.gj - a * a;
  const h = h2 > 0 ? Math.sqrt(h2) : 0;
  const u = scale(d, 1 / dist);
  const n = c.left ? [-u[1], u[0]] : [u[1], -u[0]];
  return add(add(pg, scale(u, a)), scale(n, h));
}

/**
 * Everything a drawing needs at q: joints (O1 … O5, tip), angles, cylinders (base, rod
 * and a four-bar's G, J, K), the mass centre, the two track shoes (corners) and where the
 * shoes' bottom is. `x1`: horizontal displacement of the undercarriage (nonlinear model).
 */
export function drawing(chain, q, x1 = 0) {
  const f = frames(chain, q, x1);
  const cylinders = chain.cylinders.map((c) => {
    if (c.kind === "pins") return { name: c.name, base: point(f, c.base.member, c.base.at), rod: point(f, c.rod.member, c.rod.at) };
    if (c.kind === "four_bar") {
      const j = linkJ(c, f);
      if (!j) return null;
      return {
        name: c.name,
        base: point(f, c.base.member, c.base.at),
        rod: j,
        linkage: [point(f, c.g.member, c.g.at), j, point(f, c.k.member, c.k.at)],
      };
    }
    return null;
  });
  // Mass centre: the five members' centres, then the lumped points (Chain::masses).
  let m = 0;
  let mx = 0;
  let mz = 0;
  const addMass = (mass, p) => {
    m += mass;
    mx += mass * p[0];
    mz += mass * p[1];
  };
  for (let i = 0; i < 5; i++) addMass(chain.mass[i], point(f, i, chain.t[i]));
  for (const pt of chain.points) {
    const a = pt.at;
    let p;
    if (a.member !== undefined) p = point(f, a.member, a.local);
    else if (a.linkJ !== undefined) p = cylinders[a.linkJ]?.rod ?? f.origin[a.linkJ + 2];
    else p = f.origin[a.joint];
    addMass(pt.mass, p);
  }
  // Track shoes: rigid with L1, centred at ±a, bottom h below the L1 mass centre.
  const w = chain.shoeWidth;
  const h = chain.centreHeight;
  const shoe = (c) =>
    [
      [c - w / 2, -h],
      [c + w / 2, -h],
      [c + w / 2, -h + 0.9 * h],
      [c - w / 2, -h + 0.9 * h],
    ].map((p) => add(f.origin[0], rot(f.phi[0], p)));
  return {
    joints: [...f.origin, f.tip],
    angles: f.phi,
    cylinders,
    massCentre: m > 0 ? [mx / m, mz / m] : [0, 0],
    near: shoe(chain.halfGauge),
    far: shoe(-chain.halfGauge),
    groundZ: -h,
  };
}

/**
 * The largest first-order excursions of rows `from` … `to` − 1 of `data` (rows of `width`,
 * as Run.exactRows stores them) into `peak`: `under` the largest Σ c·|q| over the
 * columns `at[0..2]` (θ0, θ1, x1), `arm` over `at[3..5]` (θ3 … θ5), with the weights
 * `c`; a column at −1 (not in the run) counts 0. One tight loop over the flat buffer: a
 * streaming run's new samples cost little even before the function is optimized.
 */
export function peaks(peak, data, width, from, to, at, c) {
  const w = at.map((i, j) => (i >= 0 ? c[j] : 0));
  const [a0, a1, a2, a3, a4, a5] = at.map((i) => Math.max(i, 0));
  const [w0, w1, w2, w3, w4, w5] = w;
  let under = peak.under;
  let arm = peak.arm;
  for (let k = from, o = from * width; k < to; k++, o += width) {
    const u = w0 * Math.abs(data[o + a0]) + w1 * Math.abs(data[o + a1]) + w2 * Math.abs(data[o + a2]);
    const m = w3 * Math.abs(data[o + a3]) + w4 * Math.abs(data[o + a4]) + w5 * Math.abs(data[o + a5]);
    if (u > under) under = u;
    if (m > arm) arm = m;
  }
  peak.under = under;
  peak.arm = arm;
  return peak;
}
