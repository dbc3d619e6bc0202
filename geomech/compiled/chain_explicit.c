      if (ok) {  /* the step Jacobian of kernel @K@, written whole by its function */
        arg[0] = @SENS_ARGS@; res[0] = sE;
        k@K@_sens(arg, res, iw, wrk, 0);
        gm_left_multiply(sE, jac, sT);
      }