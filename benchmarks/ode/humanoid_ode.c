/* The 5-DoF humanoid of dcob_jax on ODE (Open Dynamics Engine, double precision): the validation
 * reference of the MuJoCo model, built from ../shared/spec/humanoid.md §2-§7 (the original's ODE
 * settings, §6.1). Compiled at first use by benchmarks/ode/reference.py and called with ctypes.
 *
 * hode_run() builds the world (the original rebuilds it at every episode start), runs a whole
 * command sequence (17 PD targets per control tick, `substeps` ODE steps per tick) and writes one
 * record of HODE_NOUT doubles per physics step (layout: HODE_* offsets below, mirrored in
 * reference.py). hode_info() writes the model's mass properties.
 *
 * PD law (spec §5.1), per joint j and step:
 *   implicit (pd = 1): an angular motor (AMotor, one user axis = the hinge axis, attached
 *     parent -> child like the hinge) with target velocity Kp*(target - q)/Kd, FMax = torque limit
 *     and CFM = 1/Kd. ODE's step solves J*v_new = c - CFM*lambda for each row (lambda the row's
 *     force, c its target velocity), so the motor torque is
 *     lambda = Kd*(c - qdot_new) = Kp*(target - q) - Kd*qdot_new, boxed to +-FMax inside the LCP:
 *     the PD with implicit damping, seen by the contact solve.
 *   explicit (pd = 0): the original's way, tau = clip(Kp*(target - q) - Kd*qdot) added as a
 *     hinge torque before the step.
 */
#include <math.h>
#include <string.h>
#include <stdlib.h>
#include <ode/ode.h>

#define NB 18
#define NJ 17
#define MAXC 10 /* contacts per geom pair (spec §6.1) */
#define MAXCONTACT 2048

/* per-step record layout */
#define HODE_POS 0     /* torso COM (3), post-step */
#define HODE_QUAT 3    /* torso quaternion w,x,y,z (4) */
#define HODE_VEL 7     /* torso COM linear velocity, world (3) */
#define HODE_OMEGA 10  /* torso angular velocity, world (3) */
#define HODE_Q 13      /* joint angles J0..J16 (17), ODE convention */
#define HODE_QD 30     /* joint rates (17) */
#define HODE_TAU 47    /* joint torques applied in the step (17) */
#define HODE_FLOOR 64  /* raw floor-contact flag of L0..L17 in the step's collision (18) */
#define HODE_SLIP 82   /* horizontal travel in the step of the L/R foot's sole corners at or below
                          z = 1e-6 before it, mean over those corners (2) */
#define HODE_NFOOT 84  /* number of those corners of the L/R foot (2) */
#define HODE_HEAD 86   /* head COM z and its z velocity (2), post-step */
#define HODE_NCON 88   /* contacts in the step: floor, robot-robot (2) */
#define HODE_FEET 90   /* foot COMs x, y of L12 then L17 (4), post-step */
#define HODE_SLIPC 94  /* as HODE_SLIP for the step's ODE floor contact points of the foot (2) */
#define HODE_NCFOOT 96 /* number of those contact points (2) */
#define HODE_NOUT 98

/* parameters (double array) */
enum { P_KP, P_KD, P_TLIM, P_DT, P_PD_IMPLICIT, P_WORLD_CFM, P_WORLD_ERP, P_SOFT_CFM,
       P_BOUNCE, P_BOUNCE_VEL, P_MU, P_MAXC, P_GRAVITY, P_NPARAM };

int hode_nout(void) { return HODE_NOUT; }
int hode_nparam(void) { return P_NPARAM; }
int hode_double(void) { return dCheckConfiguration("ODE_double_precision"); }

enum { BOX, CAPSULE_Z, CAPSULE_Y, SPHERE };

typedef struct { int shape; double s[3]; double mass; double com[3]; } Link;
typedef struct { int parent, child; double axis[3], anchor[3], lo, hi; } Hinge;

static const double PI = 3.14159265358979323846;

/* §3.1: shape (box: full extents; capsule: radius, total length; sphere: radius), mass, COM */
static void links(Link *L) {
  Link l[NB] = {
    {BOX, {0.03700, 0.10537, 0.09315}, 0.356253, {0, 0, 0.242095}},
    {BOX, {0.04100, 0.02100, 0.03940}, 0.052400, {0.018400, 0, 0.308370}},
    {CAPSULE_Y, {0.012, 0.02961, 0}, 0.008825, {0, 0.067490, 0.273170}},
    {CAPSULE_Z, {0.012, 0.05950, 0}, 0.065151, {0, 0.082295, 0.243420}},
    {CAPSULE_Z, {0.012, 0.07227, 0}, 0.060673, {0, 0.082295, 0.177535}},
    {0}, {0}, {0},
    {SPHERE, {0.027, 0, 0}, 0.014519, {0, 0.0282, 0.185905}},
    {CAPSULE_Z, {0.018575, 0.05799, 0}, 0.110055, {0, 0.0282, 0.135525}},
    {CAPSULE_Z, {0.018575, 0.05748, 0}, 0.065151, {0, 0.0282, 0.077790}},
    {SPHERE, {0.027, 0, 0}, 0.014519, {0, 0.0282, 0.033330}},
    {BOX, {0.100, 0.061, 0.02852}, 0.056780, {0, 0.033, 0.014260}},
  };
  for (int k = 0; k < 3; k++) { l[5 + k] = l[2 + k]; l[5 + k].com[1] *= -1; }
  for (int k = 0; k < 5; k++) { l[13 + k] = l[8 + k]; l[13 + k].com[1] *= -1; }
  memcpy(L, l, sizeof(l));
}

/* §3.2: parent, child, ODE axis, world anchor, range */
static void hinges(Hinge *J) {
  const double X[3] = {1, 0, 0}, Y[3] = {0, 1, 0}, Z[3] = {0, 0, 1};
  struct { int p, c; const double *a; double an[3], lo, hi; } t[NJ] = {
    {0, 1, Z, {0.0084, 0, 0.288670}, -PI / 2, PI / 2},
    {0, 2, Y, {0, 0.052685, 0.273170}, -PI / 2, 0.99 * PI},
    {2, 3, X, {0, 0.082295, 0.273170}, -0.99 * PI, PI / 12},
    {3, 4, Y, {0, 0.082295, 0.213670}, -PI / 2, PI / 2},
    {0, 5, Y, {0, -0.052685, 0.273170}, -PI / 2, 0.99 * PI},
    {5, 6, X, {0, -0.082295, 0.273170}, -PI / 12, 0.99 * PI},
    {6, 7, Y, {0, -0.082295, 0.213670}, -PI / 2, PI / 2},
    {0, 8, X, {0, 0.023, 0.207290}, -PI / 2, PI / 9},
    {8, 9, Y, {0, 0.0282, 0.164520}, -PI / 2, PI / 2},
    {9, 10, Y, {0, 0.0282, 0.106530}, -0.78 * PI, PI / 18},
    {10, 11, Y, {0, 0.0282, 0.049050}, -PI, PI},
    {11, 12, X, {0, 0.023, 0.017610}, -PI, PI},
    {0, 13, X, {0, -0.023, 0.207290}, -PI / 9, PI / 2},
    {13, 14, Y, {0, -0.0282, 0.164520}, -PI / 2, PI / 2},
    {14, 15, Y, {0, -0.0282, 0.106530}, -0.78 * PI, PI / 18},
    {15, 16, Y, {0, -0.0282, 0.049050}, -PI, PI},
    {16, 17, X, {0, -0.023, 0.017610}, -PI, PI},
  };
  for (int j = 0; j < NJ; j++) {
    J[j].parent = t[j].p; J[j].child = t[j].c; J[j].lo = t[j].lo; J[j].hi = t[j].hi;
    for (int i = 0; i < 3; i++) { J[j].axis[i] = t[j].a[i]; J[j].anchor[i] = t[j].an[i]; }
  }
}

typedef struct {
  dWorldID world; dSpaceID space; dJointGroupID contacts; dGeomID floor;
  dBodyID body[NB]; dGeomID geom[NB]; dJointID hinge[NJ], motor[NJ];
  dJointFeedback fb[NJ];
  const double *p;
  /* per-step collision results */
  int floor_flag[NB], nfloor, nself;
  int nfoot[2]; double foot_pt[2][4 * MAXC][3];
} Sim;

static int body_index(Sim *s, dBodyID b) {
  for (int k = 0; k < NB; k++) if (s->body[k] == b) return k;
  return -1;
}

static void near_cb(void *data, dGeomID o1, dGeomID o2) {
  Sim *s = (Sim *)data;
  dBodyID b1 = dGeomGetBody(o1), b2 = dGeomGetBody(o2);
  if (b1 && b2 && dAreConnectedExcluding(b1, b2, dJointTypeContact)) return; /* jointed pair */
  dContact c[MAXC];
  int maxc = (int)s->p[P_MAXC];
  if (maxc > MAXC) maxc = MAXC;
  int n = dCollide(o1, o2, maxc, &c[0].geom, sizeof(dContact));
  int on_floor = (o1 == s->floor) || (o2 == s->floor);
  for (int i = 0; i < n; i++) {
    c[i].surface.mode = dContactBounce | dContactSoftCFM;
    c[i].surface.mu = s->p[P_MU] < 0 ? dInfinity : s->p[P_MU];
    c[i].surface.bounce = s->p[P_BOUNCE];
    c[i].surface.bounce_vel = s->p[P_BOUNCE_VEL];
    c[i].surface.soft_cfm = s->p[P_SOFT_CFM];
    dJointID j = dJointCreateContact(s->world, s->contacts, &c[i]);
    dJointAttach(j, b1, b2);
    if (on_floor) {
      int k = body_index(s, b1 ? b1 : b2);
      s->floor_flag[k] = 1;
      s->nfloor++;
      int f = k == 12 ? 0 : (k == 17 ? 1 : -1);
      if (f >= 0 && s->nfoot[f] < 4 * MAXC) {
        memcpy(s->foot_pt[f][s->nfoot[f]], c[i].geom.pos, 3 * sizeof(double));
        s->nfoot[f]++;
      }
    } else {
      s->nself++;
    }
  }
}

static void build(Sim *s, const double *p) {
  Link L[NB]; Hinge J[NJ];
  links(L); hinges(J);
  memset(s, 0, sizeof(*s));
  s->p = p;
  s->world = dWorldCreate();
  dWorldSetGravity(s->world, 0, 0, -p[P_GRAVITY]);
  dWorldSetCFM(s->world, p[P_WORLD_CFM]);
  dWorldSetERP(s->world, p[P_WORLD_ERP]);
  dWorldSetAutoDisableFlag(s->world, 0);
  s->space = dSimpleSpaceCreate(0);
  s->contacts = dJointGroupCreate(0);
  s->floor = dCreatePlane(s->space, 0, 0, 1, 0);
  for (int k = 0; k < NB; k++) {
    dMass m;
    dBodyID b = dBodyCreate(s->world);
    dGeomID g = 0;
    const Link *l = &L[k];
    switch (l->shape) {
      case BOX:
        dMassSetBoxTotal(&m, l->mass, l->s[0], l->s[1], l->s[2]);
        g = dCreateBox(s->space, l->s[0], l->s[1], l->s[2]);
        break;
      case CAPSULE_Z:
      case CAPSULE_Y: {
        double len = l->s[1] - 2 * l->s[0]; /* cylinder part */
        dMassSetCapsuleTotal(&m, l->mass, l->shape == CAPSULE_Z ? 3 : 2, l->s[0], len);
        g = dCreateCapsule(s->space, l->s[0], len);
        break;
      }
      case SPHERE:
        dMassSetSphereTotal(&m, l->mass, l->s[0]);
        g = dCreateSphere(s->space, l->s[0]);
        break;
    }
    dBodySetMass(b, &m);
    dBodySetPosition(b, l->com[0], l->com[1], l->com[2]);
    dGeomSetBody(g, b);
    if (l->shape == CAPSULE_Y) { /* the capsule's axis (geom z) along the body's y */
      dMatrix3 R;
      dRFromAxisAndAngle(R, 1, 0, 0, -PI / 2);
      dGeomSetOffsetRotation(g, R);
    }
    s->body[k] = b; s->geom[k] = g;
  }
  for (int j = 0; j < NJ; j++) {
    const Hinge *h = &J[j];
    dJointID hj = dJointCreateHinge(s->world, 0);
    dJointAttach(hj, s->body[h->parent], s->body[h->child]);
    dJointSetHingeAnchor(hj, h->anchor[0], h->anchor[1], h->anchor[2]);
    dJointSetHingeAxis(hj, h->axis[0], h->axis[1], h->axis[2]);
    dJointSetHingeParam(hj, dParamLoStop, h->lo);
    dJointSetHingeParam(hj, dParamHiStop, h->hi);
    s->hinge[j] = hj;
    if (p[P_PD_IMPLICIT] != 0) {
      dJointID mj = dJointCreateAMotor(s->world, 0);
      dJointAttach(mj, s->body[h->parent], s->body[h->child]);
      dJointSetAMotorMode(mj, dAMotorUser);
      dJointSetAMotorNumAxes(mj, 1);
      dJointSetAMotorAxis(mj, 0, 1, h->axis[0], h->axis[1], h->axis[2]);
      dJointSetAMotorParam(mj, dParamFMax, p[P_TLIM]);
      dJointSetAMotorParam(mj, dParamCFM, 1.0 / p[P_KD]);
      dJointSetAMotorParam(mj, dParamVel, 0.0);
      dJointSetFeedback(mj, &s->fb[j]);
      s->motor[j] = mj;
    }
  }
}

static void destroy(Sim *s) {
  dJointGroupDestroy(s->contacts);
  dSpaceDestroy(s->space); /* destroys the geoms */
  dWorldDestroy(s->world);
}

/* rigid-body travel of a world point p attached to body b between pose (x0, R0) and b's pose now */
static double travel_xy(const double *p, const double *x0, const double *R0, dBodyID b) {
  double d[3] = {p[0] - x0[0], p[1] - x0[1], p[2] - x0[2]}, loc[3], now[3];
  for (int i = 0; i < 3; i++) /* R0^T d (ODE dMatrix3 rows of 4) */
    loc[i] = R0[0 * 4 + i] * d[0] + R0[1 * 4 + i] * d[1] + R0[2 * 4 + i] * d[2];
  const dReal *x1 = dBodyGetPosition(b), *R1 = dBodyGetRotation(b);
  for (int i = 0; i < 3; i++)
    now[i] = x1[i] + R1[i * 4 + 0] * loc[0] + R1[i * 4 + 1] * loc[1] + R1[i * 4 + 2] * loc[2];
  return sqrt((now[0] - p[0]) * (now[0] - p[0]) + (now[1] - p[1]) * (now[1] - p[1]));
}

static void init_ode(void) {
  static int done = 0;
  if (!done) { dInitODE2(0); done = 1; }
}

/* targets: nticks x 17 (J0..J16); out: nticks*substeps x HODE_NOUT. Returns the steps run. */
int hode_run(const double *p, int nticks, int substeps, const double *targets, double *out) {
  init_ode();
  Sim *s = (Sim *)calloc(1, sizeof(Sim));
  build(s, p);
  const double kp = p[P_KP], kd = p[P_KD], tl = p[P_TLIM], dt = p[P_DT];
  int implicit = p[P_PD_IMPLICIT] != 0;
  int k = 0;
  for (int t = 0; t < nticks; t++) {
    const double *tg = targets + (size_t)t * NJ;
    for (int st = 0; st < substeps; st++, k++) {
      double *o = out + (size_t)k * HODE_NOUT;
      double tau[NJ];
      for (int j = 0; j < NJ; j++) {
        double q = dJointGetHingeAngle(s->hinge[j]), qd = dJointGetHingeAngleRate(s->hinge[j]);
        if (implicit) {
          dJointSetAMotorParam(s->motor[j], dParamVel, kp * (tg[j] - q) / kd);
        } else {
          double u = kp * (tg[j] - q) - kd * qd;
          u = u > tl ? tl : (u < -tl ? -tl : u);
          dJointAddHingeTorque(s->hinge[j], u);
          tau[j] = u;
        }
      }
      memset(s->floor_flag, 0, sizeof(s->floor_flag));
      s->nfloor = s->nself = 0; s->nfoot[0] = s->nfoot[1] = 0;
      dSpaceCollide(s->space, s, near_cb);
      double fx0[2][3], fR0[2][12];
      for (int f = 0; f < 2; f++) {
        dBodyID b = s->body[f ? 17 : 12];
        memcpy(fx0[f], dBodyGetPosition(b), 3 * sizeof(double));
        memcpy(fR0[f], dBodyGetRotation(b), 12 * sizeof(double));
      }
      dWorldStep(s->world, dt);
      dJointGroupEmpty(s->contacts);
      /* record */
      const dReal *x = dBodyGetPosition(s->body[0]), *qt = dBodyGetQuaternion(s->body[0]);
      const dReal *v = dBodyGetLinearVel(s->body[0]), *w = dBodyGetAngularVel(s->body[0]);
      for (int i = 0; i < 3; i++) { o[HODE_POS + i] = x[i]; o[HODE_VEL + i] = v[i];
                                    o[HODE_OMEGA + i] = w[i]; }
      for (int i = 0; i < 4; i++) o[HODE_QUAT + i] = qt[i];
      for (int j = 0; j < NJ; j++) {
        o[HODE_Q + j] = dJointGetHingeAngle(s->hinge[j]);
        o[HODE_QD + j] = dJointGetHingeAngleRate(s->hinge[j]);
        if (implicit) { /* the motor's torque on the parent, along the axis */
          dVector3 ax;
          dJointGetAMotorAxis(s->motor[j], 0, ax);
          const dReal *t1 = s->fb[j].t1;
          o[HODE_TAU + j] = t1[0] * ax[0] + t1[1] * ax[1] + t1[2] * ax[2];
        } else {
          o[HODE_TAU + j] = tau[j];
        }
      }
      for (int b = 0; b < NB; b++) o[HODE_FLOOR + b] = s->floor_flag[b];
      for (int f = 0; f < 2; f++) {
        double sum = 0;
        for (int i = 0; i < s->nfoot[f]; i++)
          sum += travel_xy(s->foot_pt[f][i], fx0[f], fR0[f], s->body[f ? 17 : 12]);
        o[HODE_SLIPC + f] = s->nfoot[f] ? sum / s->nfoot[f] : 0.0;
        o[HODE_NCFOOT + f] = s->nfoot[f];
        /* the sole box's corners (half extents 0.05, 0.0305, 0.01426) below the floor */
        int nc = 0;
        double csum = 0;
        for (int c = 0; c < 8; c++) {
          double loc[3] = {c & 1 ? 0.05 : -0.05, c & 2 ? 0.0305 : -0.0305,
                           c & 4 ? 0.01426 : -0.01426}, w[3];
          for (int i = 0; i < 3; i++)
            w[i] = fx0[f][i] + fR0[f][i * 4 + 0] * loc[0] + fR0[f][i * 4 + 1] * loc[1]
                   + fR0[f][i * 4 + 2] * loc[2];
          if (w[2] <= 1e-6) { csum += travel_xy(w, fx0[f], fR0[f], s->body[f ? 17 : 12]); nc++; }
        }
        o[HODE_SLIP + f] = nc ? csum / nc : 0.0;
        o[HODE_NFOOT + f] = nc;
        const dReal *fp = dBodyGetPosition(s->body[f ? 17 : 12]);
        o[HODE_FEET + 2 * f] = fp[0]; o[HODE_FEET + 2 * f + 1] = fp[1];
      }
      o[HODE_HEAD] = dBodyGetPosition(s->body[1])[2];
      o[HODE_HEAD + 1] = dBodyGetLinearVel(s->body[1])[2];
      o[HODE_NCON] = s->nfloor; o[HODE_NCON + 1] = s->nself;
      int bad = 0;
      for (int i = 0; i < HODE_NOUT; i++) if (!isfinite(o[i])) bad = 1;
      if (bad || fabs(x[0]) > 100 || fabs(x[2]) > 100) { k++; destroy(s); free(s); return k; }
    }
  }
  destroy(s);
  free(s);
  return k;
}

/* out: total mass, whole-robot COM (3), then per link: mass, COM (3), inertia diagonal (3) in the
 * body frame, i.e. 4 + 18*7 doubles */
int hode_info(const double *p, double *out) {
  init_ode();
  Sim *s = (Sim *)calloc(1, sizeof(Sim));
  build(s, p);
  double mt = 0, c[3] = {0, 0, 0};
  for (int k = 0; k < NB; k++) {
    dMass m;
    dBodyGetMass(s->body[k], &m);
    const dReal *x = dBodyGetPosition(s->body[k]);
    double *o = out + 4 + 7 * k;
    o[0] = m.mass;
    for (int i = 0; i < 3; i++) { o[1 + i] = x[i]; o[4 + i] = m.I[i * 4 + i];
                                  c[i] += m.mass * x[i]; }
    mt += m.mass;
  }
  out[0] = mt;
  for (int i = 0; i < 3; i++) out[1 + i] = c[i] / mt;
  destroy(s);
  free(s);
  return 0;
}
