# Levenberg-Marquardt with MATLAB trainlm's defaults (Hagan & Menhaj 1994); full batch, one
# step per epoch, the normal equations (J'J + mu I) d = J'e solved in float64.
name: lm
epochs: 1000       # trainlm epochs
max_fail: 6        # trainlm max_fail: consecutive validation fails
min_delta: 1.0e-3  # a validation epoch improving the best by less than this share is a fail
                   # (0 = trainlm exactly; see OptimConfig for why 1e-3)
time: null         # trainlm time (s); null = no limit
goal: 0.0          # trainlm goal: training MSE (m^2)
mu: 1.0e-3         # trainlm mu
mu_dec: 0.1        # trainlm mu_dec
mu_inc: 10.0       # trainlm mu_inc
mu_max: 1.0e+10    # trainlm mu_max
min_grad: 1.0e-7   # trainlm min_grad (norm of the MSE gradient, normalised units)
jacobian: auto     # closed_form (one hidden layer) | autograd (torch.func) | auto
