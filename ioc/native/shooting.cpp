// Compiled per-knot loops of the shooting solvers for Pinocchio models (see ioc/native/__init__.py).
//
// One call per sweep instead of one Python crossing per knot: the closed-loop rollout of the
// forward pass (policy, torque, ABA, Euler step), the linearization (ABA derivatives and the
// Euler chain rule) and the joint kinematics of the frame features. Pinocchio's algorithms come
// from the library the `pin` wheel ships (explicit template instantiation), the very code its
// Python bindings call, so the results equal the Python path's; the arithmetic around them is
// written in the same order as the numba kernels it replaces (no FMA contraction).
//
// Arrays are C-contiguous float64 numpy buffers, trusted (the Python side checks them once).
#include <Python.h>

#include <boost/python.hpp>
#include <pinocchio/algorithm/aba-derivatives.hpp>
#include <pinocchio/algorithm/aba.hpp>
#include <pinocchio/algorithm/jacobian.hpp>
#include <pinocchio/multibody.hpp>

#include <algorithm>
#include <stdexcept>
#include <string>

namespace bp = boost::python;
using Model = pinocchio::Model;
using Data = pinocchio::Data;
using Vec = Eigen::VectorXd;

namespace {

// A view of a C-contiguous float64 buffer of `n` entries (writable for outputs).
class View {
 public:
  View(const bp::object& obj, Py_ssize_t n, const char* name, bool writable = false) {
    const int flags = PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | (writable ? PyBUF_WRITABLE : 0);
    if (PyObject_GetBuffer(obj.ptr(), &buffer_, flags) != 0) {
      bp::throw_error_already_set();
    }
    if (buffer_.itemsize != 8 || buffer_.len != n * 8 || std::string(buffer_.format) != "d") {
      PyBuffer_Release(&buffer_);
      throw std::invalid_argument(std::string("ioc native: bad buffer ") + name);
    }
  }
  ~View() { PyBuffer_Release(&buffer_); }
  View(const View&) = delete;
  View& operator=(const View&) = delete;
  double* data() { return static_cast<double*>(buffer_.buf); }

 private:
  Py_buffer buffer_{};
};

// Euler step parameters: tau = B u - damping * v, v' = v + dt a, q' = q + dt (v' or v).
struct Euler {
  Eigen::MatrixXd B;  // (nv, nu)
  Vec damping;        // (nv,)
  double dt;
  bool semi_implicit;
  bool fully_actuated;
};

Euler make_euler(const bp::object& B, const bp::object& damping, int nv, int nu, double dt,
                 bool semi_implicit, bool fully_actuated) {
  Euler e{Eigen::MatrixXd(nv, nu), Vec(nv), dt, semi_implicit, fully_actuated};
  View vB(B, Py_ssize_t(nv) * nu, "B"), vd(damping, nv, "damping");
  for (int i = 0; i < nv; ++i) {
    for (int j = 0; j < nu; ++j) e.B(i, j) = vB.data()[i * nu + j];
    e.damping[i] = vd.data()[i];
  }
  return e;
}

// tau = B u - damping * v, as MultibodyDynamics.torque: u itself when fully actuated.
void torque(const Euler& e, const double* u, const double* v, Vec& tau) {
  const int nv = int(e.B.rows()), nu = int(e.B.cols());
  if (e.fully_actuated) {
    for (int i = 0; i < nv; ++i) tau[i] = u[i];
    return;
  }
  for (int i = 0; i < nv; ++i) {
    double s = 0.0;
    for (int j = 0; j < nu; ++j) s += e.B(i, j) * u[j];
    tau[i] = s - e.damping[i] * v[i];
  }
}

// The closed-loop rollout of ioc.solvers.rollout.feedback_rollout on a vector-space model:
// u_t = us_ref[t] - alpha k[t] - K[t] (x_t - xs_ref[t]) (clamped), x_{t+1} = Euler(x_t, u_t),
// with x_t moved by (alpha - 1) fs[t] first when gaps are given.
void rollout(const Model& model, Data& data, bp::object B, bp::object damping, double dt,
             bool semi_implicit, bool fully_actuated, bp::object x0, bp::object xs_ref,
             bp::object us_ref, bp::object K, bp::object k, double alpha, bool bounded,
             bp::object lb, bp::object ub, bool gaps, bp::object fs, bp::object xs_out,
             bp::object us_out) {
  const int nq = model.nq, nv = model.nv, nx = nq + nv, ndx = 2 * nv;
  View vus_ref(us_ref, bp::len(us_ref) * bp::len(us_ref[0]), "us_ref");
  const int T = int(bp::len(us_ref)), nu = int(bp::len(us_ref[0]));
  const Euler e = make_euler(B, damping, nv, nu, dt, semi_implicit, fully_actuated);
  View vx0(x0, nx, "x0"), vxs_ref(xs_ref, Py_ssize_t(T + 1) * nx, "xs_ref");
  View vK(K, Py_ssize_t(T) * nu * ndx, "K"), vk(k, Py_ssize_t(T) * nu, "k");
  View vlb(lb, nu, "lb"), vub(ub, nu, "ub");
  View vfs(fs, gaps ? Py_ssize_t(T + 1) * ndx : 1, "fs");
  View vxs(xs_out, Py_ssize_t(T + 1) * nx, "xs", true), vus(us_out, Py_ssize_t(T) * nu, "us", true);
  double *xs = vxs.data(), *us = vus.data();
  const double *pK = vK.data(), *pk = vk.data(), *pxr = vxs_ref.data(), *pur = vus_ref.data();
  Vec q(nq), v(nv), tau(nv), dx(ndx);
  std::copy(vx0.data(), vx0.data() + nx, xs);
  for (int t = 0; t <= T; ++t) {
    double* x = xs + Py_ssize_t(t) * nx;
    if (gaps) {
      const double* f = vfs.data() + Py_ssize_t(t) * ndx;
      for (int i = 0; i < nq; ++i) x[i] = x[i] + (alpha - 1.0) * f[i];
      for (int i = 0; i < nv; ++i) x[nq + i] = x[nq + i] + (alpha - 1.0) * f[nv + i];
    }
    if (t == T) break;
    const double* xr = pxr + Py_ssize_t(t) * nx;
    for (int j = 0; j < ndx; ++j) dx[j] = x[j] - xr[j];
    double* u = us + Py_ssize_t(t) * nu;
    for (int i = 0; i < nu; ++i) {
      double s = pur[Py_ssize_t(t) * nu + i] - alpha * pk[Py_ssize_t(t) * nu + i];
      const double* Ki = pK + (Py_ssize_t(t) * nu + i) * ndx;
      for (int j = 0; j < ndx; ++j) s -= Ki[j] * dx[j];
      if (bounded) s = std::min(std::max(s, vlb.data()[i]), vub.data()[i]);
      u[i] = s;
    }
    for (int i = 0; i < nq; ++i) q[i] = x[i];
    for (int i = 0; i < nv; ++i) v[i] = x[nq + i];
    torque(e, u, v.data(), tau);
    pinocchio::aba(model, data, q, v, tau, pinocchio::Convention::LOCAL);
    double* xn = x + nx;
    for (int i = 0; i < nv; ++i) {
      const double vi = v[i], v_next = vi + dt * data.ddq[i];
      xn[nq + i] = v_next;
      xn[i] = q[i] + dt * (semi_implicit ? v_next : vi);
    }
  }
}

// fx[t], fu[t] of an Euler step from computeABADerivatives, as euler_knot_jacobians.
void linearize(const Model& model, Data& data, bp::object B, bp::object damping, double dt,
               bool semi_implicit, bool fully_actuated, bp::object xs, bp::object us,
               bp::object fx_out, bp::object fu_out) {
  const int nq = model.nq, nv = model.nv, nx = nq + nv, ndx = 2 * nv;
  const int N = int(bp::len(us)), nu = int(bp::len(us[0]));
  const Euler e = make_euler(B, damping, nv, nu, dt, semi_implicit, fully_actuated);
  View vxs(xs, Py_ssize_t(N) * nx, "xs"), vus(us, Py_ssize_t(N) * nu, "us");
  View vfx(fx_out, Py_ssize_t(N) * ndx * ndx, "fx", true);
  View vfu(fu_out, Py_ssize_t(N) * ndx * nu, "fu", true);
  Vec q(nq), v(nv), tau(nv);
  for (int t = 0; t < N; ++t) {
    const double* x = vxs.data() + Py_ssize_t(t) * nx;
    for (int i = 0; i < nq; ++i) q[i] = x[i];
    for (int i = 0; i < nv; ++i) v[i] = x[nq + i];
    if (e.fully_actuated) {
      for (int i = 0; i < nv; ++i) tau[i] = vus.data()[Py_ssize_t(t) * nu + i];
    } else {  // as MultibodyDynamics._knot_torques: us @ B.T - damping * v
      for (int i = 0; i < nv; ++i) {
        double s = 0.0;
        for (int j = 0; j < nu; ++j) s += vus.data()[Py_ssize_t(t) * nu + j] * e.B(i, j);
        tau[i] = s - e.damping[i] * v[i];
      }
    }
    pinocchio::computeABADerivatives(model, data, q, v, tau);
    double* fx = vfx.data() + Py_ssize_t(t) * ndx * ndx;
    double* fu = vfu.data() + Py_ssize_t(t) * ndx * nu;
    for (int i = 0; i < nv; ++i) {
      for (int j = 0; j < nv; ++j) {
        const double a_q = dt * data.ddq_dq(i, j);
        const double a_v = dt * (data.ddq_dv(i, j) - data.Minv(i, j) * e.damping[j]);
        fx[(nv + i) * ndx + j] = a_q;
        fx[(nv + i) * ndx + nv + j] = a_v;
        fx[i * ndx + j] = semi_implicit ? dt * a_q : 0.0;
        fx[i * ndx + nv + j] = semi_implicit ? dt * a_v : 0.0;
      }
      fx[i * ndx + nv + i] += dt;
      fx[i * ndx + i] += 1.0;
      fx[(nv + i) * ndx + nv + i] += 1.0;
      for (int j = 0; j < nu; ++j) {
        double s = 0.0;
        for (int p = 0; p < nv; ++p) s += data.Minv(i, p) * e.B(p, j);
        s *= dt;
        fu[(nv + i) * nu + j] = s;
        fu[i * nu + j] = semi_implicit ? dt * s : 0.0;
      }
    }
  }
}

// computeJointJacobians at knots [start, stop): joint Jacobians (N, 6, nv) and the placement of
// one joint (N, 3), (N, 3, 3), as KinematicsEvaluator._joint_kinematics.
void joint_kinematics(const Model& model, Data& data, bp::object qs, int start, int stop,
                      int joint, bp::object J_out, bp::object p_out, bp::object R_out) {
  const int nq = model.nq, nv = model.nv;
  const int N = int(bp::len(qs));
  View vqs(qs, Py_ssize_t(N) * nq, "qs"), vJ(J_out, Py_ssize_t(N) * 6 * nv, "J", true);
  View vp(p_out, Py_ssize_t(N) * 3, "p", true), vR(R_out, Py_ssize_t(N) * 9, "R", true);
  Vec q(nq);
  for (int t = start; t < stop; ++t) {
    for (int i = 0; i < nq; ++i) q[i] = vqs.data()[Py_ssize_t(t) * nq + i];
    pinocchio::computeJointJacobians(model, data, q);
    double* J = vJ.data() + Py_ssize_t(t) * 6 * nv;
    for (int r = 0; r < 6; ++r)
      for (int c = 0; c < nv; ++c) J[r * nv + c] = data.J(r, c);
    const auto& M = data.oMi[joint];
    for (int r = 0; r < 3; ++r) {
      vp.data()[Py_ssize_t(t) * 3 + r] = M.translation()[r];
      for (int c = 0; c < 3; ++c) vR.data()[Py_ssize_t(t) * 9 + r * 3 + c] = M.rotation()(r, c);
    }
  }
}

void translate(const std::invalid_argument& e) { PyErr_SetString(PyExc_ValueError, e.what()); }

}  // namespace

BOOST_PYTHON_MODULE(_ioc_native) {
  bp::register_exception_translator<std::invalid_argument>(&translate);
  bp::scope().attr("pinocchio_version") = PINOCCHIO_VERSION;
  bp::def("rollout", &rollout);
  bp::def("linearize", &linearize);
  bp::def("joint_kinematics", &joint_kinematics);
}
