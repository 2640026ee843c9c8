#include <emmintrin.h>
#include <stdio.h>
#include <time.h>
#include <x86intrin.h>
int main(){
  __m128d a[8]; for(int i=0;i<8;i++) a[i]=_mm_set_pd(1.0+i*1e-3, 2.0+i*1e-3);
  __m128d d=_mm_set1_pd(1.0000001);
  long N=100000000;
  struct timespec t0,t1; clock_gettime(CLOCK_MONOTONIC,&t0);
  unsigned long long c0=__rdtsc();
  for(long i=0;i<N;i++){ for(int k=0;k<8;k++) a[k]=_mm_div_pd(a[k],d); __asm__ volatile("" : "+x"(a[0]),"+x"(a[1]),"+x"(a[2]),"+x"(a[3]),"+x"(a[4]),"+x"(a[5]),"+x"(a[6]),"+x"(a[7])); }
  unsigned long long c1=__rdtsc();
  clock_gettime(CLOCK_MONOTONIC,&t1);
  double ns=(t1.tv_sec-t0.tv_sec)*1e9+(t1.tv_nsec-t0.tv_nsec);
  double s=0; for(int i=0;i<8;i++) s+=_mm_cvtsd_f64(a[i]);
  printf("ns per divpd %.3f, tsc per divpd %.3f (sum %g)\n", ns/(N*8.0), (double)(c1-c0)/(N*8.0), s);
}
